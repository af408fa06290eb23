"""Faults of the grasp session under the service's supervisor, against the emulators.

Unplugging the hand (its pty closes mid-grasp) must leave the Falcon pushing nothing within a
stated time, the service must survive, restart the session with backoff and get back to work,
and an orderly stop must leave nothing running.
"""

from __future__ import annotations

import io
import threading
import time

from telehaptic.config import ServiceSettings, Settings
from telehaptic.grasp.session import GraspSession
from telehaptic.service import Notifier, Service, StructuredLog

SAFE_WITHIN_S = 0.5  # stated bound: device loss -> zero Falcon force


def test_hand_unplugged_mid_grasp_is_made_safe_and_the_session_restarts():
    session = GraspSession(Settings().grasp, sim=True, objects=("tennis_ball",) * 50)
    log_stream = io.StringIO()
    settings = ServiceSettings(supervise_period_s=0.01, restart_backoff_initial_s=0.05,
                               restart_backoff_max_s=0.2, stop_timeout_s=5.0)
    service = Service([session], settings, StructuredLog(log_stream), Notifier(environ={}))
    result = {}
    runner = threading.Thread(target=lambda: result.setdefault("code", service.run()))
    runner.start()
    try:
        deadline = time.monotonic() + 30
        # Unplug while the fingers squeeze the ball and the operator feels it.
        while not (session.master and session.master.loop.snapshot()["force_n"][2] > 0.5):
            assert time.monotonic() < deadline, "never felt a grasp"
            time.sleep(0.002)
        first_master = session.master
        unplugged_at = time.monotonic()
        session.slave.emulator.close()  # the hand's cable is pulled
        # The Falcon renders no force within the stated time (safe_state zeroes the law, then
        # the loop is stopped, which sends a zero-torque frame).
        while True:
            snapshot = first_master.loop.snapshot()
            safe = not first_master.loop.running or snapshot["force_n"] == (0.0, 0.0, 0.0)
            if safe and "session_fault" in log_stream.getvalue():
                break
            assert time.monotonic() - unplugged_at < SAFE_WITHIN_S, log_stream.getvalue()[-2000:]
            time.sleep(0.002)
        # The supervisor restarts the session on a fresh (re-plugged) hand and it works again.
        while not (session.master is not first_master and session.slave
                   and session.slave.slave.phase.name == "GRASPING"):
            assert time.monotonic() < deadline + 30, log_stream.getvalue()[-2000:]
            time.sleep(0.01)
    finally:
        service.request_stop("test done")
        runner.join(timeout=30)
    assert result.get("code") == 0, log_stream.getvalue()[-2000:]
    log = log_stream.getvalue()
    assert "event=session_fault" in log and "restart" in log
    # Nothing left running: the loop and the slave thread are gone.
    assert not session.master.loop.running
    assert session.slave.thread is not None and not session.slave.thread.is_alive()


def test_falcon_comm_fault_and_overrun_storm_are_reported_as_session_faults():
    # The Falcon loop itself zeroes force on a comm fault (tests/core/test_falcon_loop.py); here:
    # the session turns it, and an overrun storm, into faults the supervisor acts on.
    session = GraspSession(Settings().grasp, sim=True, objects=("sponge",))
    session.start()
    try:
        assert "fault" not in session.status()
        real_status = session.master.status

        def patched(**changes):
            def status():
                out = real_status()
                for key, value in changes.items():
                    out[key] = value if key != "loop" else {**out["loop"], **value}
                return out
            return status

        session.master.status = patched(comm_fault=True)
        fault = session.status()["fault"]
        assert fault["kind"] == "device_lost" and "Falcon" in fault["detail"]
        session.master.status = patched(loop={"ticks": 5000, "overruns": 2000})
        fault = session.status()["fault"]
        assert fault["kind"] == "overrun_storm" and "2000 overruns" in fault["detail"]
    finally:
        session.stop()


def test_falcon_unplugged_mid_grasp_zeroes_force_and_the_session_restarts():
    # The Falcon on a pty through the driver's hardware path; the pty's far end goes away.
    session = GraspSession(Settings().grasp, sim=True, objects=("tennis_ball",) * 50,
                           falcon_over_pty=True)
    log_stream = io.StringIO()
    settings = ServiceSettings(supervise_period_s=0.01, restart_backoff_initial_s=0.05,
                               restart_backoff_max_s=0.2, stop_timeout_s=5.0)
    service = Service([session], settings, StructuredLog(log_stream), Notifier(environ={}))
    result = {}
    runner = threading.Thread(target=lambda: result.setdefault("code", service.run()))
    runner.start()
    try:
        deadline = time.monotonic() + 30
        while not (session.master and session.master.loop.snapshot()["force_n"][2] > 0.5):
            assert time.monotonic() < deadline, "never felt a grasp"
            time.sleep(0.002)
        first_master = session.master
        unplugged_at = time.monotonic()
        first_master.sim_pty.close()  # the USB cable pulled
        while first_master.loop.running and \
                first_master.loop.snapshot()["force_n"] != (0.0, 0.0, 0.0):
            assert time.monotonic() - unplugged_at < SAFE_WITHIN_S
            time.sleep(0.002)
        while "Falcon stopped answering" not in log_stream.getvalue():
            assert time.monotonic() - unplugged_at < 5.0, log_stream.getvalue()[-2000:]
            time.sleep(0.01)
        while not (session.master is not first_master and session.slave
                   and session.slave.slave.phase.name == "GRASPING"):
            assert time.monotonic() < deadline + 30, log_stream.getvalue()[-2000:]
            time.sleep(0.01)
    finally:
        service.request_stop("test done")
        runner.join(timeout=30)
    log = log_stream.getvalue()
    assert result.get("code") == 0, log[-2000:]
    assert "kind=device_lost" in log
    assert not session.master.loop.running

