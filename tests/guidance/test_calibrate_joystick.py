"""`telehaptic calibrate joystick` against the SideWinder emulator behind its UDP transport."""

from __future__ import annotations

import json

import tomllib
from telehaptic.drivers import sidewinder
from telehaptic.drivers.hid.udp import UdpHidServer

from telehaptic import cli
from telehaptic.guidance.calibrate_joystick import ScriptedHand, calibrate


def test_sim_calibration_finds_the_range_the_force_direction_and_the_deadman(tmp_path, capsys):
    config = tmp_path / "telehaptic.toml"
    config.write_text('[guidance]\nsigma = 0.4\n', encoding="utf-8")
    code = cli.main(["calibrate", "joystick", "--sim", "--seconds", "2.5", "--config",
                     str(config), "--json"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert result["ok"] and result["range_ok"] and result["force_ok"]
    assert result["low"] == [-1.0, -1.0] and result["high"] == [1.0, 1.0]
    assert all(m >= 0.2 for m in result["force_moved"])
    assert result["deadman_button"] == 3  # the scripted hand holds button 3
    written = tomllib.loads(config.read_text(encoding="utf-8"))
    assert written["guidance"] == {"sigma": 0.4, "deadman_button": 3}  # kept the rest


class HeldStick(ScriptedHand):
    """A hand that never lets go: the wall cannot move the stick (as a wrong-way or dead
    force axis would not)."""

    def __call__(self, step: str, text: str) -> None:
        super().__call__(step, text)
        if step == "force":  # held firmly where the range sweep left it
            x, y = self.emulator.stick_position
            self.emulator.hand.hold_at(x, y, 5000.0)


def test_a_stick_the_force_cannot_move_fails_and_writes_nothing():
    emulator = sidewinder.SidewinderEmulator()
    emulator.start()
    server = UdpHidServer(emulator, "127.0.0.1", 0).start()
    hand = HeldStick(emulator)
    try:
        with sidewinder.open(server.url) as joystick:
            result = calibrate(joystick, server.url, 1.5, hand)
    finally:
        hand.close()
        server.close()
        emulator.stop()
    assert result.range_ok
    assert not result.force_ok and not result.ok
    assert max(abs(m) for m in result.force_moved) < 0.05
    assert not emulator.playing  # the test wall was stopped again


def test_bad_arguments_exit_2(capsys):
    assert cli.main(["calibrate", "joystick", "--sim", "--seconds", "0"]) == 2
    assert "--seconds must be positive" in capsys.readouterr().err
