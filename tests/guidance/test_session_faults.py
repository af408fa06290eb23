"""The guidance session's device loss under the service's supervisor, against the emulators.

The robot's serial cable or the joystick's USB cable pulled mid-session: within a stated time
the joystick pushes nothing (an unplugged joystick has no power to push with; see
`unplug_joystick` for its emulator), the service survives, restarts the session with backoff on
a fresh emulated world, and an orderly stop leaves nothing running.
"""

from __future__ import annotations

import io
import threading
import time

import pytest

from telehaptic.config import ServiceSettings, Settings
from telehaptic.guidance.session import GuidanceSession
from telehaptic.service import Notifier, Service, StructuredLog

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
def test_device_unplugged_under_the_service_is_made_safe_and_restarted(unplug):
    session = GuidanceSession(Settings().guidance, sim=True)
    log_stream = io.StringIO()
    settings = ServiceSettings(supervise_period_s=0.01, restart_backoff_initial_s=0.05,
                               restart_backoff_max_s=0.2, stop_timeout_s=10.0)
    service = Service([session], settings, StructuredLog(log_stream), Notifier(environ={}))
    result = {}
    runner = threading.Thread(target=lambda: result.setdefault("code", service.run()))
    runner.start()
    try:
        deadline = time.monotonic() + 30
        while not (session.world is not None and session.world.joystick_device.playing):
            assert time.monotonic() < deadline, "no wall ever played"
            time.sleep(0.01)
        first_world = session.world
        unplugged_at = time.monotonic()
        walls_must_stop = unplug(first_world)
        while (walls_must_stop and first_world.joystick_device.playing) \
                or "event=session_fault" not in log_stream.getvalue():
            assert time.monotonic() - unplugged_at < SAFE_WITHIN_S, log_stream.getvalue()[-1500:]
            time.sleep(0.005)
        # restarted on a fresh world, and walls play again
        while not (session.world is not None and session.world is not first_world
                   and session.world.joystick_device.playing):
            assert time.monotonic() < deadline + 30, log_stream.getvalue()[-1500:]
            time.sleep(0.01)
    finally:
        service.request_stop("test done")
        runner.join(timeout=30)
    log = log_stream.getvalue()
    assert result.get("code") == 0, log[-1500:]
    assert "kind=device_lost" in log and "restart" in log
    assert not runner.is_alive()
    alive = [t.name for t in threading.enumerate() if t is not threading.current_thread()
             and not t.daemon]
    assert alive == [], alive
