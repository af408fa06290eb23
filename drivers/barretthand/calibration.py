"""Fingertip force from strain gauges: seed 001 eq. 6 and eq. 7.

    F_fi = k_f (S_i - S0_i)        (eq. 6, with the unloaded reading S0 taken out)
    F_z  = (1/3) sum_i F_fi        (eq. 7, the force the master renders)

S in counts, F in newtons. The contact point is assumed to be at the fingertip, as in the seed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from .models import FINGERS, HandModel

__all__ = ["StrainCalibration", "averaged_force_n"]


@dataclass(frozen=True)
class StrainCalibration:
    """Per-finger unloaded reading S0 (counts) and gain k_f (N per count)."""

    zero_counts: Mapping[int, float]
    gain_n_per_count: Mapping[int, float]

    @classmethod
    def nominal(cls, model: HandModel) -> StrainCalibration:
        """The model's typical S0 and k_f, before any calibration."""
        return cls(
            {f: float(model.strain_unloaded_counts) for f in FINGERS},
            {f: model.strain_force_n_per_count for f in FINGERS},
        )

    def with_zero_from_samples(
        self, samples: Sequence[Mapping[int, int | float]]
    ) -> StrainCalibration:
        """New S0: the mean of readings taken with nothing touching the fingers."""
        if not samples:
            raise ValueError("zero calibration needs at least one unloaded strain sample")
        zero = {}
        for finger in self.zero_counts:
            values = [s[finger] for s in samples if s.get(finger) is not None]
            if not values:
                raise ValueError(f"zero calibration: no strain samples for finger {finger}")
            zero[finger] = sum(values) / len(values)
        return StrainCalibration(zero, dict(self.gain_n_per_count))

    def with_gain_from_loads(
        self, finger: int, strain_counts: Sequence[float], forces_n: Sequence[float]
    ) -> StrainCalibration:
        """New k_f for `finger`: least squares through S0 of known fingertip loads."""
        if len(strain_counts) != len(forces_n) or not strain_counts:
            raise ValueError("gain calibration needs equal, non-empty strain and force lists")
        zero = self.zero_counts[finger]
        deltas = [s - zero for s in strain_counts]
        denominator = sum(d * d for d in deltas)
        if denominator == 0.0:
            raise ValueError(
                f"gain calibration for finger {finger}: every reading equals S0 = {zero}; "
                "load the fingertip"
            )
        gain = sum(d * f for d, f in zip(deltas, forces_n, strict=True)) / denominator
        gains = dict(self.gain_n_per_count)
        gains[finger] = gain
        return StrainCalibration(dict(self.zero_counts), gains)

    def force_n(self, finger: int, strain_counts: float) -> float:
        """Seed eq. 6 for one finger."""
        return self.gain_n_per_count[finger] * (strain_counts - self.zero_counts[finger])

    def forces_n(self, strain: Mapping[int, float | None]) -> dict[int, float]:
        return {
            f: self.force_n(f, s)
            for f, s in strain.items()
            if s is not None and f in self.zero_counts
        }

    def averaged_force_n(self, strain: Mapping[int, float | None]) -> float:
        """Seed eq. 7 over the fingers whose strain is given."""
        return averaged_force_n(self.forces_n(strain).values())


def averaged_force_n(finger_forces_n: Sequence[float] | object) -> float:
    """Seed eq. 7: the mean of the fingertip forces (0 when none is known)."""
    forces = list(finger_forces_n)  # type: ignore[call-overload]
    return sum(forces) / len(forces) if forces else 0.0
