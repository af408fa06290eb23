"""The README's main command: `telehaptic run --sim --duration 10` on a fresh install.

Both sessions run on the emulators at once and must complete their tasks inside the 10 s:
guidance centres the target and holds in the grasp zone without touching; grasp pre-estimates
and grasps all five seed objects.
"""

from __future__ import annotations

import json
import subprocess
import sys


def test_run_sim_completes_both_sessions_in_ten_seconds(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "telehaptic", "run", "--sim", "--duration", "10", "--json"],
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
