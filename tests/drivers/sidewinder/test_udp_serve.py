"""The joystick driver against the emulator over a real socket (hid+udp on loopback), and the
`telehaptic sim sidewinder --serve` command in a separate process."""

import os
import subprocess
import sys
import time

import pytest
from telehaptic.drivers import sidewinder
from telehaptic.drivers.hid.transport import HidClosedError, HidError, open_hid
from telehaptic.drivers.hid.udp import UdpHidServer, parse_udp_url
from telehaptic.drivers.sidewinder import Condition, PoolFullError, SidewinderEmulator


@pytest.fixture
def served():
    emulator = SidewinderEmulator()
    emulator.start()
    server = UdpHidServer(emulator).start()
    yield emulator, server
    server.close()
    emulator.stop()


def test_wall_over_udp_pulls_the_stick(served):
    emulator, server = served
    with sidewinder.open(server.url) as joystick:
        assert joystick.transport.report_descriptor() == emulator.report_descriptor
        emulator.hand.hold_at(-0.5, 0.5, stiffness_n_per_m=500.0)
        joystick.set_spring_walls(Condition(3000, 8000, 8000, 10000, 10000, 300),
                                  Condition(-3000, 8000, 8000, 10000, 10000, 300))
        emulator.hand.release()
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:  # wait (real time) until the stick has settled
            state = joystick.read_state(timeout_s=2.0)
            if abs(state.x - 0.3) < 0.05 and abs(state.y + 0.3) < 0.05 and emulator.force == (
                    0.0, 0.0):
                break
            time.sleep(0.05)
        assert abs(state.x - 0.3) < 0.05 and abs(state.y + 0.3) < 0.05
        assert joystick.pool().simultaneous_effects_max == 40
    assert emulator.effects == {}  # closing freed the wall


def test_device_errors_cross_the_socket(served):
    emulator, server = served
    transport = open_hid(server.url)
    with pytest.raises(HidError, match=r"device rejected: .*not allocated"):
        transport.write_output(bytes.fromhex("03 09 00 00 00 00 00 00 00"))
    emulator.ram_pool_size = 0
    joystick = sidewinder.Joystick(transport)
    with pytest.raises(PoolFullError):
        joystick.upload(sidewinder.spring(Condition()))
    joystick.close()


def test_no_server_is_reported():
    with pytest.raises(HidClosedError, match=r"no emulator is serving|no answer"):
        open_hid("hid+udp://127.0.0.1:9")
    with pytest.raises(ValueError, match="expected hid\\+udp://HOST:PORT"):
        parse_udp_url("hid+udp://nohost")


def test_sim_command_is_registered():
    from telehaptic.cli import SIM_DEVICES

    assert SIM_DEVICES["sidewinder"][0] == "telehaptic.drivers.sidewinder.sim_main"


def test_sim_command_serves_in_another_process():
    # The module `telehaptic sim sidewinder` runs, started alone so that this test does not
    # depend on every other command importing cleanly.
    process = subprocess.Popen(
        [sys.executable, "-m", "telehaptic.drivers.sidewinder.sim_main", "--serve",
         "--duration", "30"],
        stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        url = process.stdout.readline().strip()
        assert url.startswith("hid+udp://127.0.0.1:")
        with sidewinder.open(url) as joystick:
            joystick.set_spring_wall(0, Condition(5000, 10000, 10000, 10000, 10000, 0))
            state = joystick.read_state(timeout_s=5.0)
            assert -1.0 <= state.x <= 1.0
            assert joystick.wall.playing
    finally:
        process.terminate()
        assert process.wait(timeout=10) == 0
