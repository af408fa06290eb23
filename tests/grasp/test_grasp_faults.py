"""Faults of the grasp session under the service's supervisor, against the emulators.

A device unplugged mid-grasp (the hand's pty, or the Falcon's) must leave the Falcon pushing
nothing within a stated time; the service must survive, restart the session with backoff and
get back to work; an orderly stop must leave nothing running.
"""

from __future__ import annotations

from telehaptic.config import Settings
from telehaptic.grasp.session import GraspSession

SAFE_WITHIN_S = 0.5  # stated bound: device loss -> zero Falcon force


def grasp_felt(session: GraspSession) -> bool:
    return bool(session.master and session.master.loop.snapshot()["force_n"][2] > 0.5)


def falcon_safe(master) -> bool:
    return not master.loop.running or master.loop.snapshot()["force_n"] == (0.0, 0.0, 0.0)


def grasping_again(session: GraspSession, first_master) -> bool:
    return bool(session.master is not first_master and session.slave
                and session.slave.slave.phase.name == "GRASPING")


def test_hand_unplugged_mid_grasp_is_made_safe_and_the_session_restarts(supervised):
    session = GraspSession(Settings().grasp, sim=True, objects=("tennis_ball",) * 50)
    with supervised(session) as run:
        # Unplug while the fingers squeeze the ball and the operator feels it.
        run.wait_for(lambda: grasp_felt(session), 30, "a grasp felt")
        first_master = session.master
        session.slave.emulator.close()  # the hand's cable is pulled
        # safe_state zeroes the force law; stopping the loop then sends a zero-torque frame.
        run.wait_for(lambda: falcon_safe(first_master) and "session_fault" in run.log,
                     SAFE_WITHIN_S, "zero Falcon force and a reported fault")
        run.wait_for(lambda: grasping_again(session, first_master), 30, "a restarted grasp")
    assert run.result.get("code") == 0, run.log[-2000:]
    assert "event=session_fault" in run.log and "restart" in run.log
    # Nothing left running: the loop and the slave thread are gone.
    assert not session.master.loop.running
    assert session.slave.thread is not None and not session.slave.thread.is_alive()


def test_falcon_unplugged_mid_grasp_zeroes_force_and_the_session_restarts(supervised):
    # The Falcon on a pty through the driver's hardware path; the pty's far end goes away.
    session = GraspSession(Settings().grasp, sim=True, objects=("tennis_ball",) * 50,
                           falcon_over_pty=True)
    with supervised(session) as run:
        run.wait_for(lambda: grasp_felt(session), 30, "a grasp felt")
        first_master = session.master
        first_master.sim_pty.close()  # the USB cable pulled
        run.wait_for(lambda: falcon_safe(first_master), SAFE_WITHIN_S, "zero Falcon force")
        run.wait_for(lambda: "Falcon stopped answering" in run.log, 5.0, "the fault reported")
        run.wait_for(lambda: grasping_again(session, first_master), 30, "a restarted grasp")
    assert run.result.get("code") == 0, run.log[-2000:]
    assert "kind=device_lost" in run.log
    assert not session.master.loop.running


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
