"""The emulated hand's mechanics: finger and spread kinematics, motors, Hunt-Crossley contact.

Geometry (a planar simplification, documented in docs/devices/barretthand.md): each finger is a
rigid link of length `FINGER_LENGTH_M` hinged at `KNUCKLE_OFFSET_M` from the grasp axis. At joint
angle theta (0 = open, pointing straight up) the fingertip is at lateral distance
    d(theta) = KNUCKLE_OFFSET_M - FINGER_LENGTH_M sin(theta)
from the axis. An object of half-width R centred on the axis is touched when d = R, and the
penetration is x = R - d (metres), its rate xdot = L cos(theta) thetadot. The contact force is
the object's Hunt-Crossley law. The object is held in place (a fingertip grasp against a fixed
object, as in the seed's pre-contact), so each finger sees its own contact.

Motors: velocity-controlled with a first-order lag set by the proportional gain; a closing
finger stalls where the elastic contact force reaches its force limit (the worm drive does not
back-drive, so a stalled finger stays where it is). The spread has no contact.

Strain gauge: S = S0 + F / k_f, rounded and clipped to the gauge's range (plus optional noise).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from .models import FINGERS, SPREAD, HandModel
from .objects import ObjectPreset

KNUCKLE_OFFSET_M = 0.06
FINGER_LENGTH_M = 0.12
STALL_FORCE_N = 15.0  # fingertip force at which a closing finger's motor stalls
MAX_SUBSTEP_S = 0.001
# Per-finger strain offsets and gain errors of the emulated gauges, so calibration matters.
_STRAIN_ZERO_OFFSETS = {1: -7.0, 2: 4.0, 3: 11.0}
_STRAIN_GAIN_ERRORS = {1: 1.03, 2: 0.97, 3: 1.0}


@dataclass
class MotorState:
    position_counts: float
    velocity_counts_per_s: float = 0.0  # actual
    command_counts_per_s: float = 0.0  # what the motor is asked to do
    force_limit_n: float = STALL_FORCE_N
    stalled: bool = False
    # ground truth for fingers
    penetration_m: float = 0.0
    penetration_rate_m_s: float = 0.0
    contact_force_n: float = 0.0


@dataclass
class HandPhysics:
    model: HandModel
    obj: ObjectPreset | None = None
    strain_noise_counts: float = 0.0
    seed: int = 0
    tracking_rate_per_s: float = 200.0  # velocity lag at the default gain
    motors: dict[int, MotorState] = field(default_factory=dict)
    time_s: float = 0.0

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)
        if not self.motors:
            for motor in (*FINGERS, SPREAD):
                # Power-up: a little off the open stop (clear of every preset), until HI.
                self.motors[motor] = MotorState(0.02 * self.model.counts_max(motor))
        self.strain_zero_counts = {
            f: self.model.strain_unloaded_counts + _STRAIN_ZERO_OFFSETS[f] for f in FINGERS
        }
        self.strain_gain_n_per_count = {
            f: self.model.strain_force_n_per_count * _STRAIN_GAIN_ERRORS[f] for f in FINGERS
        }
        self._update_contacts()

    # --- geometry ----------------------------------------------------------------------------

    def angle_rad(self, motor: int) -> float:
        return self.model.counts_to_rad(motor, self.motors[motor].position_counts)

    def penetration_m(self, theta_rad: float) -> float:
        if self.obj is None:
            return -math.inf
        return self.obj.half_width_m - KNUCKLE_OFFSET_M + FINGER_LENGTH_M * math.sin(theta_rad)

    def stall_angle_rad(self, force_limit_n: float) -> float:
        """Joint angle where the elastic contact force reaches `force_limit_n` (closing)."""
        if self.obj is None:
            return math.inf
        x = self.obj.penetration_for_force_m(force_limit_n)
        s = (x - self.obj.half_width_m + KNUCKLE_OFFSET_M) / FINGER_LENGTH_M
        return math.asin(s) if s < 1.0 else math.inf

    # --- dynamics ------------------------------------------------------------------------------

    def step(self, dt_s: float, gains: dict[int, int] | None = None) -> None:
        """Advance by `dt_s`, in substeps of at most 1 ms."""
        remaining = dt_s
        while remaining > 1e-12:
            h = min(MAX_SUBSTEP_S, remaining)
            self._substep(h, gains or {})
            remaining -= h
            self.time_s += h
        self._update_contacts()

    def _substep(self, h: float, gains: dict[int, int]) -> None:
        for motor, state in self.motors.items():
            gain = gains.get(motor)  # RealTime LCPG; None = the motor's own default gain
            target = 0.0 if gain == 0 else state.command_counts_per_s  # 0: no torque, holds
            rate = self.tracking_rate_per_s * (1.0 if gain is None else gain / 100.0)
            velocity = state.velocity_counts_per_s + (1.0 - math.exp(-rate * h)) * (
                target - state.velocity_counts_per_s)
            old = state.position_counts
            limit = float(self.model.counts_max(motor))
            free = old + velocity * h
            new = min(max(free, 0.0), limit)
            blocked = new != free  # at a joint stop
            stalled = False
            if motor != SPREAD and self.obj is not None and new > old:
                stall_counts = self.stall_angle_rad(state.force_limit_n) / (
                    self.model.rad_per_count(motor))
                if new > stall_counts:
                    new = max(old, stall_counts)
                    stalled = blocked = True
            state.position_counts = new
            state.stalled = stalled
            # Against a stop or an object the motor moves only as far as it can.
            state.velocity_counts_per_s = (new - old) / h if blocked else velocity

    def _update_contacts(self) -> None:
        for finger in FINGERS:
            state = self.motors[finger]
            theta = self.angle_rad(finger)
            x = self.penetration_m(theta)
            if self.obj is None or x <= 0.0:
                state.penetration_m = max(x, 0.0) if self.obj is not None else 0.0
                state.penetration_rate_m_s = 0.0
                state.contact_force_n = 0.0
                continue
            theta_dot = state.velocity_counts_per_s * self.model.rad_per_count(finger)
            state.penetration_m = x
            state.penetration_rate_m_s = FINGER_LENGTH_M * math.cos(theta) * theta_dot
            state.contact_force_n = self.obj.force_n(x, state.penetration_rate_m_s)

    def set_object(self, obj: ObjectPreset | None) -> None:
        self.obj = obj
        self._update_contacts()

    # --- sensors --------------------------------------------------------------------------

    def strain_counts(self, finger: int) -> int:
        force = self.motors[finger].contact_force_n
        value = self.strain_zero_counts[finger] + force / self.strain_gain_n_per_count[finger]
        if self.strain_noise_counts > 0.0:
            value += self._rng.gauss(0.0, self.strain_noise_counts)
        return min(max(round(value), 0), self.model.strain_counts_max)

    def stop_all(self) -> None:
        for state in self.motors.values():
            state.command_counts_per_s = 0.0
            state.velocity_counts_per_s = 0.0
        self._update_contacts()
