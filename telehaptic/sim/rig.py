"""A kinematic gripper camera: the arm reduced to a Cartesian point that follows stick commands.

It stands in for the arm in pure-simulation tests of the guidance loop (the ARCOS emulator with
the real 5-DOF kinematics is the session's business). Like the real system, the stick is sampled
into a new arm target only every `command_period_s` (200 ms in the seed) and the camera then moves
towards it at a limited speed, so the image lags the stick.

Mapping (T_Joy^Arm, position control, re-referenced on each mode change so that switching
the stick's y axis from the image plane to the optical axis does not make the arm jump):
- lateral mode: stick x -> camera world +x, stick y -> camera world +y;
- approach mode: stick x -> camera world +x, stick y -> down the optical axis (towards the table).
The camera looks straight down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from telehaptic.sim.scene import CameraPose


@dataclass(frozen=True)
class RigConfig:
    metres_per_di_lateral: float = 1.5e-5  # full stick travel (10000) = 15 cm sideways
    metres_per_di_approach: float = 4.0e-5  # full stick travel = 40 cm along the optical axis
    command_period_s: float = 0.2
    max_speed_m_s: float = 0.12
    min_height_m: float = 0.0  # the arm cannot go through the table

    def __post_init__(self) -> None:
        if not (self.metres_per_di_lateral > 0 and self.metres_per_di_approach > 0):
            raise ValueError("stick-to-arm scales must be positive")
        if not (self.command_period_s > 0 and self.max_speed_m_s > 0):
            raise ValueError("command period and speed must be positive")


class KinematicGripperCamera:
    def __init__(self, config: RigConfig, start_m: tuple[float, float, float]) -> None:
        self.config = config
        self.position_m = np.asarray(start_m, dtype=float).copy()
        self.target_m = self.position_m.copy()
        self._reference_m = self.position_m.copy()
        self._reference_stick = np.zeros(2)
        self.approach_mode = False
        self._since_command_s = config.command_period_s  # command on the first step
        self.commands_sent = 0

    def set_mode(self, approach: bool, stick_di: tuple[float, float]) -> None:
        if approach == self.approach_mode:
            return
        self.approach_mode = approach
        self._reference_m = self.target_m.copy()
        self._reference_stick = np.asarray(stick_di, dtype=float).copy()

    def _target_for(self, stick_di: np.ndarray) -> np.ndarray:
        c = self.config
        d = stick_di - self._reference_stick
        target = self._reference_m.copy()
        target[0] += c.metres_per_di_lateral * d[0]
        if self.approach_mode:
            target[2] -= c.metres_per_di_approach * d[1]
        else:
            target[1] += c.metres_per_di_lateral * d[1]
        target[2] = max(target[2], c.min_height_m)
        return target

    def step(self, dt_s: float, stick_di: tuple[float, float]) -> None:
        self._since_command_s += dt_s
        if self._since_command_s >= self.config.command_period_s - 1e-9:
            self._since_command_s = 0.0
            self.target_m = self._target_for(np.asarray(stick_di, dtype=float))
            self.commands_sent += 1
        delta = self.target_m - self.position_m
        distance = float(np.linalg.norm(delta))
        max_step = self.config.max_speed_m_s * dt_s
        if distance <= max_step:
            self.position_m = self.target_m.copy()
        else:
            self.position_m = self.position_m + delta * (max_step / distance)

    def stick_equivalent_di(self) -> tuple[float, float]:
        """The stick position that would command the camera's actual position (T_Joy^Arm^-1):
        what the guidance controller takes as the manipulator's current position."""
        c = self.config
        d = self.position_m - self._reference_m
        x = self._reference_stick[0] + d[0] / c.metres_per_di_lateral
        if self.approach_mode:
            y = self._reference_stick[1] - d[2] / c.metres_per_di_approach
        else:
            y = self._reference_stick[1] + d[1] / c.metres_per_di_lateral
        return (float(x), float(y))

    def pose(self) -> CameraPose:
        x, y, z = self.position_m
        return CameraPose.looking_down(float(x), float(y), float(z))
