"""The guidance session's device loss under the service's supervisor, against the emulators.

The robot's serial cable or the joystick's USB cable pulled mid-session: within a stated time
the joystick pushes nothing (an unplugged joystick has no power to push with; see
`unplug_joystick` for its emulator), the service survives, restarts the session with backoff on
a fresh emulated world, and an orderly stop leaves nothing running.
"""

from __future__ import annotations

import threading

import pytest

from telehaptic.config import Settings
from telehaptic.guidance.session import GuidanceSession

SAFE_WITHIN_S = 2.5  # stated bound: device lost -> joystick walls off (ARCOS lost-link 2 s)


def unplug_robot(world) -> bool:
    """The serial cable pulled; the session must then turn the joystick's walls off."""
    world.robot.unplug()
    return True


def unplug_joystick(world) -> bool:
    """The joystick's USB cable pulled: nothing answers any more. An unplugged stick has no
    power to push with; the emulator keeps its effect table, so only the fault is checked."""
    world._hid_server.stop()
    return False


@pytest.mark.parametrize("unplug", [unplug_robot, unplug_joystick])
def test_device_unplugged_under_the_service_is_made_safe_and_restarted(unplug, supervised):
    session = GuidanceSession(Settings().guidance, sim=True)
    with supervised(session) as run:
        run.wait_for(lambda: session.world is not None and session.world.joystick_device.playing,
                     30, "a wall playing")
        first_world = session.world
        walls_must_stop = unplug(first_world)
        run.wait_for(lambda: not (walls_must_stop and first_world.joystick_device.playing)
                     and "event=session_fault" in run.log, SAFE_WITHIN_S, "safe and reported")
        # restarted on a fresh world, and walls play again
        run.wait_for(lambda: session.world is not None and session.world is not first_world
                     and session.world.joystick_device.playing, 30, "walls after the restart")
    assert run.result.get("code") == 0, run.log[-1500:]
    assert "kind=device_lost" in run.log and "restart" in run.log
    alive = [t.name for t in threading.enumerate() if t is not threading.current_thread()
             and not t.daemon]
    assert alive == [], alive
