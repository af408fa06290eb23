"""Robot-parameter table: per-model conversion factors and limits, keyed by SYNC2 subclass.

Values are the public ARIA parameter-file facts for each model ("p3at-sh" is the Pioneer 3-AT
with ARCOS firmware, the robot of seed 000). They turn device units into SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ArcosConfigError

__all__ = ["ROBOT_PARAMS", "ArcosConfigError", "RobotParams", "SonarUnit", "params_for"]


@dataclass(frozen=True)
class SonarUnit:
    number: int
    x_mm: float
    y_mm: float
    heading_deg: float


@dataclass(frozen=True)
class RobotParams:
    subclass: str
    angle_conv_rad: float  # radians per angle unit
    dist_conv: float  # mm per position unit
    vel_conv: float  # mm/s per velocity unit
    range_conv: float  # mm per sonar unit
    diff_conv: float  # (right - left)/2 in mm/s times this = rad/s
    vel2_divisor: float
    max_velocity_mm_s: float
    max_rot_velocity_deg_s: float
    robot_radius_mm: float
    robot_width_mm: float
    robot_length_mm: float
    has_move_command: bool
    switch_to_baud: int
    sonar_units: tuple[SonarUnit, ...]

    @property
    def effective_track_mm(self) -> float:
        """Wheel separation implied by DiffConvFactor: omega = (R - L) / track."""
        return 2.0 / self.diff_conv


def _sonar(rows: list[tuple[int, int, int]]) -> tuple[SonarUnit, ...]:
    return tuple(SonarUnit(i, x, y, h) for i, (x, y, h) in enumerate(rows))


P3AT_SONAR = _sonar([
    (147, 136, 90), (193, 119, 50), (227, 79, 30), (245, 27, 10),
    (245, -27, -10), (227, -79, -30), (193, -119, -50), (147, -136, -90),
    (-144, -136, -90), (-189, -119, -130), (-223, -79, -150), (-241, -27, -170),
    (-241, 27, 170), (-223, 79, 150), (-189, 119, 130), (-144, 136, 90),
])

P3DX_SONAR = _sonar([
    (69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10),
    (166, -27, -10), (148, -78, -30), (114, -119, -50), (69, -136, -90),
    (-157, -136, -90), (-203, -119, -130), (-237, -78, -150), (-255, -27, -170),
    (-255, 27, 170), (-237, 78, 150), (-203, 119, 130), (-157, 136, 90),
])

ROBOT_PARAMS: dict[str, RobotParams] = {
    "p3at-sh": RobotParams(
        subclass="p3at-sh", angle_conv_rad=2 * math.pi / 4096, dist_conv=1.0, vel_conv=1.0,
        range_conv=1.0, diff_conv=0.0034, vel2_divisor=20, max_velocity_mm_s=1200,
        max_rot_velocity_deg_s=300, robot_radius_mm=500, robot_width_mm=505,
        robot_length_mm=626, has_move_command=True, switch_to_baud=38400,
        sonar_units=P3AT_SONAR,
    ),
    "p3dx-sh": RobotParams(
        subclass="p3dx-sh", angle_conv_rad=2 * math.pi / 4096, dist_conv=1.0, vel_conv=1.0,
        range_conv=1.0, diff_conv=0.0056, vel2_divisor=20, max_velocity_mm_s=2200,
        max_rot_velocity_deg_s=500, robot_radius_mm=250, robot_width_mm=425,
        robot_length_mm=511, has_move_command=True, switch_to_baud=38400,
        sonar_units=P3DX_SONAR,
    ),
    # An old PSOS Pioneer 1, kept to show (and test) non-unity conversion factors.
    "psos1x": RobotParams(
        subclass="psos1x", angle_conv_rad=0.0061359, dist_conv=0.05066, vel_conv=2.5332,
        range_conv=0.1734, diff_conv=0.00333333, vel2_divisor=4, max_velocity_mm_s=400,
        max_rot_velocity_deg_s=100, robot_radius_mm=220, robot_width_mm=400,
        robot_length_mm=500, has_move_command=False, switch_to_baud=0, sonar_units=(),
    ),
}


def params_for(subclass: str) -> RobotParams:
    """Parameters for a SYNC2 subclass (case-insensitive); ArcosConfigError if unknown."""
    key = subclass.strip().lower()
    try:
        return ROBOT_PARAMS[key]
    except KeyError:
        known = ", ".join(sorted(ROBOT_PARAMS))
        raise ArcosConfigError(
            f"robot subclass {subclass!r} is not in the parameter table (known: {known}); "
            "pass params= to connect() to use another model"
        ) from None
