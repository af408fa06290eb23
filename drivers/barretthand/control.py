"""Velocity control toward a commanded finger position, as the seed's hand runs.

The hand is driven in velocity mode (RealTime LCV); this proportional law with a speed limit
turns a position target into the velocity to send each cycle. A small dead band stops the
fingers from hunting around the target (the LCV datum has a 1/16-count resolution).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["VelocityController"]


@dataclass
class VelocityController:
    gain_per_s: float = 8.0  # commanded velocity per unit of position error, 1/s
    max_velocity_rad_s: float = 1.0
    dead_band_rad: float = 0.002

    def __post_init__(self) -> None:
        if self.gain_per_s <= 0 or self.max_velocity_rad_s <= 0 or self.dead_band_rad < 0:
            raise ValueError(
                "VelocityController needs gain_per_s > 0, max_velocity_rad_s > 0 and "
                f"dead_band_rad >= 0, got {self}"
            )

    def velocity_rad_s(self, target_rad: float, position_rad: float) -> float:
        error = target_rad - position_rad
        if abs(error) <= self.dead_band_rad:
            return 0.0
        command = self.gain_per_s * error
        return max(-self.max_velocity_rad_s, min(self.max_velocity_rad_s, command))
