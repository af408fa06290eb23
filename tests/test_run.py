"""`telehaptic run`: sessions from the factory registry, live lines, summary, recording."""

from __future__ import annotations

import argparse
import io
import json
import os
import signal
import subprocess
import sys
import time
from contextlib import redirect_stderr, redirect_stdout

import pytest

from telehaptic import run as run_mod
from telehaptic import sessions
from telehaptic.recording import read_recording
from telehaptic.sessions import FACTORIES, SessionFactory


class Counter:
    """A session that finishes after a number of supervisor polls."""

    def __init__(self, name, polls_to_done=3):
        self.name = name
        self.polls = 0
        self.polls_to_done = polls_to_done
        self.calls = []

    def start(self): self.calls.append("start")
    def stop(self): self.calls.append("stop")
    def safe_state(self): self.calls.append("safe_state")

    def status(self):
        self.polls += 1
        return {"state": "counting", "summary": f"poll {self.polls}",
                "done": self.polls >= self.polls_to_done}

    def healthy(self): return True


def run_cli(argv):
    # The command's own parser (telehaptic.cli imports every command; keep these tests to ours).
    parser = argparse.ArgumentParser()
    run_mod.add_arguments(parser)
    args = parser.parse_args(argv)
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = run_mod.main(args)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture
def fake_factories(monkeypatch, tmp_path):
    built = {}

    def make(name, count=1):
        def create(context):
            made = [Counter(f"{name}{i or ''}") for i in range(count)]
            built[name] = (context, made)
            return made
        return create

    # Only the fakes: the real sessions (guidance, grasp) are tested in their own packages.
    for real in [name for name in FACTORIES if name != "demo"]:
        monkeypatch.delitem(FACTORIES, real)
    monkeypatch.setitem(FACTORIES, "alpha", SessionFactory(make("alpha"), lambda s: True, "a"))
    monkeypatch.setitem(FACTORIES, "beta", SessionFactory(make("beta", 2),
                                                          lambda s: s.guidance.enabled, "b"))
    monkeypatch.setenv("RUNTIME_DIRECTORY", str(tmp_path / "run"))
    return built


def test_all_runs_every_enabled_factory_and_prints_json_summary(fake_factories):
    code, out, err = run_cli(["--sim", "--json", "--duration", "15"])
    assert code == 0
    summary = json.loads(out)
    assert set(summary) == {"alpha", "beta", "beta1"}
    assert all(entry["state"] == "done" for entry in summary.values())
    assert summary["alpha"]["status"]["summary"] == "poll 3"
    assert "event=service_ready" in err  # logs go to stderr with --json
    context, made = fake_factories["beta"]
    assert context.sim is True and context.duration_s == 15
    assert made[0].calls == ["start", "stop"]


def test_disabled_factory_is_left_out_of_all(fake_factories, tmp_path):
    config = tmp_path / "c.toml"
    config.write_text("[guidance]\nenabled = false\n")
    code, out, _ = run_cli(["--config", str(config), "--json", "--duration", "15"])
    assert code == 0
    assert set(json.loads(out)) == {"alpha"}
    assert fake_factories["alpha"][0].sim is False


def test_one_session_by_name(fake_factories):
    code, out, _ = run_cli(["--sim", "--session", "alpha", "--json"])
    assert code == 0 and set(json.loads(out)) == {"alpha"}


def test_bad_config_exits_2_naming_the_key(tmp_path):
    config = tmp_path / "c.toml"
    config.write_text("[guidance]\nsigma = 3\n")
    code, _, err = run_cli(["--config", str(config)])
    assert code == 2
    assert "guidance.sigma = 3: expected" in err


def test_nothing_enabled_exits_2(monkeypatch):
    monkeypatch.setattr(sessions, "FACTORIES", {})
    monkeypatch.setattr(run_mod, "FACTORIES", {})
    code, _, err = run_cli(["--sim", "--duration", "1"])
    assert code == 2 and "no session to run" in err


def test_demo_session_end_to_end_with_recording(tmp_path, monkeypatch):
    monkeypatch.setenv("RUNTIME_DIRECTORY", str(tmp_path / "run"))
    config = tmp_path / "c.toml"
    config.write_text(f'[recording]\nenabled = true\ndirectory = "{tmp_path / "rec"}"\n'
                      "snapshot_rate_hz = 50\n")
    code, out, err = run_cli(["--config", str(config), "--sim", "--session", "demo",
                              "--json", "--duration", "15"])
    assert code == 0, err
    demo = json.loads(out)["demo"]
    assert demo["state"] == "done" and demo["faults"] == []
    status = demo["status"]
    assert status["iteration"] == status["iterations"] == 5
    assert status["ordered_correctly"] == 5  # the estimates order the seed objects right
    assert "demo: " in err  # live lines on stderr
    (path,) = (tmp_path / "rec").glob("demo-*.mcap")
    recording = read_recording(path)
    estimates = recording.series("/estimate")
    assert estimates["k"].size == 25  # five objects, five iterations
    from telehaptic.drivers.barretthand.objects import OBJECTS

    assert set(estimates["object"]) == {preset.name for preset in OBJECTS.values()}
    timing = recording.series("/loop_timing")
    assert list(timing["loop"]) == ["estimator"] * 5
    assert [e["new"] for e in recording.events("state")] == ["starting", "running", "done"]


def test_run_as_a_command_line_program(tmp_path):
    env_runtime = tmp_path / "rt"
    result = subprocess.run(
        [sys.executable, "-m", "telehaptic", "run", "--sim", "--session", "demo"],
        capture_output=True, text=True, timeout=120, check=False,
        env={**os.environ, "RUNTIME_DIRECTORY": str(env_runtime)},
    )
    assert result.returncode == 0, result.stderr
    assert "summary:" in result.stdout
    assert "demo: done | complete 5/5" in result.stdout


def test_status_of_a_running_daemon_then_sigterm(tmp_path):
    """The real programs: `telehaptic run` serving its socket, `telehaptic status` asking it,
    SIGTERM ending the run in order with exit 0."""
    runtime = tmp_path / "rt"
    env = {**os.environ, "RUNTIME_DIRECTORY": str(runtime)}
    daemon = subprocess.Popen(
        [sys.executable, "-m", "telehaptic", "run", "--sim", "--session", "demo",
         "--duration", "60", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    socket_path = runtime / "status.sock"
    try:
        document = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if socket_path.exists():
                asked = subprocess.run(
                    [sys.executable, "-m", "telehaptic", "status", "--json"],
                    capture_output=True, text=True, env=env, timeout=60, check=False)
                if asked.returncode == 0:
                    document = json.loads(asked.stdout)
                    demo = document["sessions"]["demo"]
                    if demo["state"] == "running" and demo["status"].get("iteration", 0) >= 1:
                        break
            time.sleep(0.1)
        assert document is not None, "the daemon never answered"
        assert document["sessions"]["demo"]["status"]["loops"]["estimator"]["period_s"] == 0.5
        text = subprocess.run([sys.executable, "-m", "telehaptic", "status"],
                              capture_output=True, text=True, env=env, timeout=60, check=False)
        assert text.returncode == 0
        assert "demo: running | estimating" in text.stdout
        daemon.send_signal(signal.SIGTERM)
        out, err = daemon.communicate(timeout=60)
    finally:
        if daemon.poll() is None:
            daemon.kill()
            daemon.wait()
    assert daemon.returncode == 0, err
    assert "event=service_stopping reason=SIGTERM" in err
    assert json.loads(out)["demo"]["state"] == "stopped"
    assert not socket_path.exists()
