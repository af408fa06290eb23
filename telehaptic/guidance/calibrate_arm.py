"""`telehaptic calibrate arm`: check the Pioneer Arm for the guidance session, write its port.

Steps (announced on stderr):

1. start: ARMINFOpac (servo table: each joint's limits in degrees), status stream, power, init,
   check (the "good" bit);
2. home: ARM_HOME, then every joint must report its home ticks;
3. ready: the session's ready pose (home moved by `SessionOptions.ready_offset_m`) must be
   reachable inside the joint limits; the camera pose there (forward kinematics) is reported;
4. speed: joint 1 stepped by `--step-ticks` and back, timed from the command to the ARMpac
   showing the target: the servo rate in ticks/s and what it means at the camera;
5. home again (the arm is left at home, powered).

`--config FILE` gets `[guidance] robot_url` (unless `--sim`) when every check passed. `--sim`
runs against the ARCOS emulator on a pty. Exit 1 if a check failed, 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class ArmCalibration:
    url: str
    version: str
    limits_deg: list[tuple[float, float]]  # joints 1..5
    good: bool
    homed: bool
    ready_reachable: bool
    ready_camera_m: list[float]  # in the robot frame
    servo_ticks_per_s: float
    camera_mm_per_tick: float  # joint 1 at the ready pose

    @property
    def ok(self) -> bool:
        return self.good and self.homed and self.ready_reachable and self.servo_ticks_per_s > 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--url", default=None,
                        help="robot (default: [guidance] robot_url of --config)")
    parser.add_argument("--sim", action="store_true", help="the ARCOS emulator on a pty")
    parser.add_argument("--config", metavar="FILE", default=None,
                        help="config file to write [guidance] robot_url to")
    parser.add_argument("--step-ticks", type=int, default=10,
                        help="joint 1 step for the speed measurement (default 10)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def calibrate(robot, url: str, step_ticks: int, timeout_s: float = 15.0) -> ArmCalibration:
    from telehaptic.drivers.arcos import ArcosArmError, ticks_to_degrees
    from telehaptic.guidance.session import SessionOptions

    arm = robot.arm
    _say("[start] arm info, power, init, check")
    arm.start()
    info = arm.info
    limits = []
    for j, joint in enumerate(info.joints[:5], 1):
        a, b = (ticks_to_degrees(j, t, joint) for t in (joint.min_ticks, joint.max_ticks))
        limits.append((min(a, b), max(a, b)))
    good = bool(arm.status.good)

    _say("[home] ARM_HOME")
    arm.home()
    try:
        arm.wait_until_still(timeout_s)
        homed = all(arm.joint_ticks[j] == info.joints[j].home_ticks for j in range(5))
    except ArcosArmError:
        homed = False

    _say("[ready] the guidance session's ready pose")
    kinematics = arm.kinematics
    home = arm.joint_positions_rad()[:5]
    _, rotation = kinematics.forward(home)
    offset = rotation.T @ np.asarray(SessionOptions().ready_offset_m, dtype=float)
    step = kinematics.solve_camera_step(home, *offset)
    ready_reachable = step.position_error_m < 1e-3 and not step.limited
    position, _ = kinematics.forward(step.joints_rad)
    if ready_reachable:
        arm.set_joint_positions_rad([float(a) for a in step.joints_rad[:5]], clamp=True)
        arm.wait_until_still(timeout_s)
        position, rotation = kinematics.forward(arm.joint_positions_rad()[:5])

    _say(f"[speed] joint 1 by {step_ticks} ticks and back")
    start_ticks = arm.joint_ticks[0]
    joint1 = info.joints[0]
    target = min(max(start_ticks + step_ticks, joint1.min_ticks), joint1.max_ticks)
    moved = abs(target - start_ticks)
    rates = []
    for goal in (target, start_ticks):
        sent = time.monotonic()
        arm.move_joint_ticks(1, goal)
        arm.wait_until_still(timeout_s)
        rates.append(moved / max(time.monotonic() - sent, 1e-6))
    # The ARMpac only comes every SIP cycle, so the arrival is seen up to a cycle late: a lower
    # bound of the servo rate.
    ticks_per_s = float(min(rates)) if moved else 0.0
    # Joint 1 turns the camera about the base axis: its radius there times one tick's angle.
    radius_m = math.hypot(position[0] - kinematics.base_position_m[0],
                          position[1] - kinematics.base_position_m[1])
    mm_per_tick = 1e3 * radius_m * math.radians(90.0 / joint1.ticks_per_90_deg)

    _say("[home] back home")
    arm.home()
    arm.wait_until_still(timeout_s)
    return ArmCalibration(url=url, version=info.version, limits_deg=limits, good=good,
                          homed=homed, ready_reachable=bool(ready_reachable),
                          ready_camera_m=[float(v) for v in position],
                          servo_ticks_per_s=ticks_per_s, camera_mm_per_tick=mm_per_tick)


def main(args: argparse.Namespace) -> int:
    from telehaptic.config import ConfigError, load_settings, update_config_file
    from telehaptic.drivers import arcos

    if not 1 <= args.step_ticks <= 100:
        print(f"--step-ticks must be 1..100, got {args.step_ticks}", file=sys.stderr)
        return 2
    url = args.url
    if url is None and not args.sim:
        try:
            url = load_settings(args.config).guidance.robot_url
        except (ConfigError, OSError) as exc:
            print(exc, file=sys.stderr)
            return 2
    emulator = None
    if args.sim:
        emulator = arcos.Emulator(timing=arcos.EmulatorTiming(
            arm_power_settle_s=0.3, arm_init_s=0.2, arm_check_s=0.05))
        url = emulator.serve_pty()
    try:
        try:
            robot = arcos.connect(url)
        except (arcos.ArcosError, OSError) as exc:
            print(f"cannot connect to the robot at {url}: {exc}", file=sys.stderr)
            return 1
        with robot:
            try:
                result = calibrate(robot, url, args.step_ticks)
            except arcos.ArcosError as exc:
                print(f"arm check failed: {exc}", file=sys.stderr)
                return 1
    finally:
        if emulator is not None:
            emulator.close()
    low_high = ", ".join(f"{lo:.0f}..{hi:.0f}" for lo, hi in result.limits_deg)
    _say(f"{result.version}: limits (deg) {low_high}; good {result.good}, homed "
         f"{result.homed}, ready pose {'reachable' if result.ready_reachable else 'NOT REACHABLE'}"
         f" (camera at {', '.join(f'{v:.3f}' for v in result.ready_camera_m)} m); servo "
         f"{result.servo_ticks_per_s:.0f} ticks/s, {result.camera_mm_per_tick:.1f} mm per "
         f"joint-1 tick at the camera")
    if args.config is not None and result.ok and not args.sim:
        try:
            update_config_file(args.config, "guidance", {"robot_url": url})
        except (ConfigError, OSError) as exc:
            print(exc, file=sys.stderr)
            return 2
        _say(f"wrote [guidance] robot_url to {args.config}")
    if args.json:
        print(json.dumps({**asdict(result), "ok": result.ok}, indent=2))
    return 0 if result.ok else 1
