"""The README's main command: `telehaptic run --sim` on a fresh install.

Both sessions run on the emulators at once and must complete their tasks (typically in about
9 s; the bound is the default 20 s, for a shared, loaded 2-core machine):
guidance centres the target and holds in the grasp zone without touching; grasp pre-estimates
and grasps all five seed objects.
"""

from __future__ import annotations

import json
import subprocess
import sys


def test_run_sim_completes_both_sessions(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "telehaptic", "run", "--sim", "--json"],
        capture_output=True, text=True, timeout=120,
        env={"RUNTIME_DIRECTORY": str(tmp_path), "PATH": "/usr/bin:/bin"},
    )
    assert run.returncode == 0, run.stderr[-3000:]
    summary = json.loads(run.stdout)
    assert set(summary) == {"guidance", "grasp"}
    guidance = summary["guidance"]["status"]
    assert summary["guidance"]["state"] == "done", guidance
    assert guidance["centering"]["completed"] and guidance["approaching"]["completed"]
    assert not guidance["approaching"]["touched"]
    grasp = summary["grasp"]["status"]
    assert grasp["done"], grasp.get("summary")
    names = [o["name"] for o in grasp["result"]["objects"]]
    assert names == ["sponge", "foam", "tennis_ball", "rubber", "tin_box"]
    assert "event=service_stopped exit_code=0" in run.stderr
    assert 'reason="all sessions finished"' in run.stderr  # done before the bound


def test_sigterm_mid_run_makes_both_sessions_safe_and_exits_0(tmp_path):
    import signal
    import time

    process = subprocess.Popen(
        [sys.executable, "-m", "telehaptic", "run", "--sim", "--duration", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={"RUNTIME_DIRECTORY": str(tmp_path), "PATH": "/usr/bin:/bin"},
    )
    try:
        time.sleep(4.0)  # both sessions running: walls playing, hand grasping
        sent = time.monotonic()
        process.send_signal(signal.SIGTERM)
        out, err = process.communicate(timeout=30)
        took_s = time.monotonic() - sent
    finally:
        if process.poll() is None:
            process.kill()
    logs = out + err  # structured log lines go to stdout (stderr with --json)
    assert process.returncode == 0, logs[-3000:]
    assert 'event=service_stopping reason=SIGTERM' in logs
    assert "event=service_stopped exit_code=0" in logs
    assert "safe_state_failed" not in logs
    assert took_s < 10.0  # stated bound: an orderly stop of both sessions within 10 s
