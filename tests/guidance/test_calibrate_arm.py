"""`telehaptic calibrate arm` against the ARCOS emulator on a pty."""

from __future__ import annotations

import json

import pytest
from telehaptic.drivers import arcos

from telehaptic import cli
from telehaptic.guidance.calibrate_arm import calibrate

FAST = arcos.EmulatorTiming(arm_power_settle_s=0.3, arm_init_s=0.2, arm_check_s=0.05)


def test_sim_calibration_checks_the_arm_and_reaches_the_ready_pose(capsys):
    assert cli.main(["calibrate", "arm", "--sim", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["ok"] and result["good"] and result["homed"] and result["ready_reachable"]
    # The emulator's servo table (80 ticks per 90 deg, center 128): joint 1 spans
    # (10 - 128) * 90 / 80 = -132.75 .. (245 - 128) * 90 / 80 = 131.6, negated for joints 1-3.
    assert result["limits_deg"][0] == pytest.approx([-131.625, 132.75])
    assert result["servo_ticks_per_s"] > 0
    assert result["ready_camera_m"][2] > 0.2  # lifted above home (0.158 m)
    assert 3.0 < result["camera_mm_per_tick"] < 10.0


def test_a_robot_without_an_arm_is_named():
    emulator = arcos.Emulator(arm=False, timing=FAST)
    try:
        url = emulator.serve_pty()
        with arcos.connect(url) as robot, pytest.raises(arcos.ArcosNoArmError, match="No arm"):
            calibrate(robot, url, 10)
    finally:
        emulator.close()


def test_bad_step_exits_2(capsys):
    assert cli.main(["calibrate", "arm", "--sim", "--step-ticks", "0"]) == 2
    assert "--step-ticks must be 1..100" in capsys.readouterr().err
