"""A simulated human operator holding the force-feedback joystick.

The hand-and-handle is modelled as a first-order admittance: the stick moves at a speed
proportional to the net force on it. Two parts make up that force: the wall force the joystick's
motors apply (felt at once, passively) and the operator's own response to it, which follows the
guidance after a reaction delay (the operator "goes with" what they feel). On top come an optional
constant push of the operator's own (an eager or reluctant hand) and low-pass hand tremor.
Positions and forces are in DirectInput units (-10000..10000).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from telehaptic.guidance.law import DI_MAX, AxisWall, wall_force


@dataclass(frozen=True)
class OperatorConfig:
    admittance_per_s: float = 4.0  # stick speed (units/s) per unit of net force
    follow_gain: float = 1.0  # how strongly the operator adds to the felt force
    reaction_delay_s: float = 0.15
    tremor_di: float = 30.0  # std of hand tremor force
    tremor_bandwidth_hz: float = 4.0
    own_push_di: tuple[float, float] = (0.0, 0.0)  # constant force of the operator's own intent
    seed: int = 0

    def __post_init__(self) -> None:
        if self.admittance_per_s <= 0:
            raise ValueError(f"admittance must be positive, got {self.admittance_per_s}")
        if self.reaction_delay_s < 0 or self.follow_gain < 0 or self.tremor_di < 0:
            raise ValueError("reaction delay, follow gain and tremor must be >= 0")


class SimulatedOperator:
    def __init__(
        self, config: OperatorConfig = OperatorConfig(), start_di: tuple[float, float] = (0.0, 0.0)
    ) -> None:
        self.config = config
        self.position_di = np.asarray(start_di, dtype=float).copy()
        self._rng = np.random.default_rng(config.seed)
        self._tremor = np.zeros(2)
        self._felt: deque[tuple[float, np.ndarray]] = deque()
        self.time_s = 0.0

    def step(self, walls: tuple[AxisWall, AxisWall], dt_s: float) -> np.ndarray:
        """Advance the stick by dt under the given walls; returns the new position."""
        force = (
            wall_force(walls[0], self.position_di[0]),
            wall_force(walls[1], self.position_di[1]),
        )
        return self.step_force(force, dt_s)

    def step_force(self, force_di: tuple[float, float], dt_s: float) -> np.ndarray:
        """Advance the stick by dt under a force the device renders (DirectInput units,
        positive = towards +axis), e.g. the SideWinder emulator's output scaled to full force."""
        cfg = self.config
        wall = np.asarray(force_di, dtype=float)
        if wall.shape != (2,) or not np.all(np.isfinite(wall)):
            raise ValueError(f"stick force must be two finite numbers, got {force_di!r}")
        self._felt.append((self.time_s, wall))
        cutoff = self.time_s - cfg.reaction_delay_s + 1e-12
        while len(self._felt) >= 2 and self._felt[1][0] <= cutoff:
            self._felt.popleft()
        delayed = self._felt[0][1] if self._felt[0][0] <= cutoff else np.zeros(2)
        if cfg.tremor_di > 0:
            # AR(1) low-pass noise whose stationary standard deviation is tremor_di.
            rho = float(np.exp(-2 * np.pi * cfg.tremor_bandwidth_hz * dt_s))
            noise = self._rng.standard_normal(2) * cfg.tremor_di * np.sqrt(1 - rho * rho)
            self._tremor = rho * self._tremor + noise
        net = wall + cfg.follow_gain * delayed + np.asarray(cfg.own_push_di) + self._tremor
        self.position_di = np.clip(
            self.position_di + cfg.admittance_per_s * net * dt_s, -DI_MAX, DI_MAX
        )
        self.time_s += dt_s
        return self.position_di.copy()
