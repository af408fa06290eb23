"""BarrettHand models: ranges, strain resolution and RealTime field widths per hand.

Velocity units on the wire, for both models: the hand's velocity unit is 1/16 encoder count per
millisecond servo tick. MCV/MOV (16..4080) are in that unit, and an LCV datum is 4 bits integer,
4 bits fraction, times LCVC, which is the same unit (Barrett manual, 6.2.1). LFV is whole counts
per tick, divided by LFVC. The 1 ms tick is our assumption (the manuals do not state it); it
gives the default MCV of 100 a finger speed of about 50 deg/s on the BH8-262.

The BH8-280 is a CAN hand whose serial mode speaks the same commands. Its positions (0..199111)
do not fit the BH8-262's 2-byte LFAP, and its strain gauges read 0..4095, so in RealTime this
project sends its LFAP/LFBP as 4-byte and its LFS as 2-byte big-endian fields. That width choice
is ours, documented in docs/devices/barretthand.md; the BH8-262 widths are the manual's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["BH8_262", "BH8_280", "MODELS", "HandModel", "detect_model", "get_model"]

FINGERS = (1, 2, 3)
SPREAD = 4
ALL_MOTORS = (1, 2, 3, 4)


@dataclass(frozen=True)
class HandModel:
    name: str
    finger_counts_max: int
    spread_counts_max: int
    finger_range_rad: float  # inner-link travel from fully open to fully closed
    spread_range_rad: float
    strain_counts_max: int  # full scale of the strain gauge reading
    strain_unloaded_counts: int  # typical reading with nothing touching the fingertip
    strain_force_n_per_count: float  # typical k_f (seed eq. 6)
    strain_feedback_bytes: int  # LFS width in a RealTime feedback block
    position_feedback_bytes: int  # LFAP / LFBP width
    temperature_feedback_bytes: int  # LFT width (1 on firmware 4.4)
    default_close_velocity: int  # MCV, 1/16 count per ms
    default_open_velocity: int  # MOV
    default_spread_velocity: int
    firmware_version: str  # what VERS answers on the emulator

    def counts_max(self, motor: int) -> int:
        return self.spread_counts_max if motor == SPREAD else self.finger_counts_max

    def rad_per_count(self, motor: int) -> float:
        if motor == SPREAD:
            return self.spread_range_rad / self.spread_counts_max
        return self.finger_range_rad / self.finger_counts_max

    def counts_to_rad(self, motor: int, counts: float) -> float:
        return counts * self.rad_per_count(motor)

    def rad_to_counts(self, motor: int, angle_rad: float) -> int:
        counts = round(angle_rad / self.rad_per_count(motor))
        return min(max(counts, 0), self.counts_max(motor))

    def velocity_units_to_rad_s(self, motor: int, units: float) -> float:
        """Hand velocity units (1/16 count per ms) to rad/s."""
        return units / 16.0 * 1000.0 * self.rad_per_count(motor)

    def rad_s_to_velocity_units(self, motor: int, velocity_rad_s: float) -> float:
        return velocity_rad_s / self.rad_per_count(motor) / 1000.0 * 16.0


BH8_262 = HandModel(
    name="BH8-262",
    finger_counts_max=17500,
    spread_counts_max=3150,
    finger_range_rad=math.radians(140.0),
    spread_range_rad=math.radians(180.0),
    strain_counts_max=255,
    strain_unloaded_counts=128,  # mid-scale of the 8-bit gauge (our assumption)
    strain_force_n_per_count=2.0 * 9.81 / 127.0,  # about +-2 kg over half the scale
    strain_feedback_bytes=1,
    position_feedback_bytes=2,
    temperature_feedback_bytes=1,
    default_close_velocity=100,
    default_open_velocity=100,
    default_spread_velocity=60,
    firmware_version="BH8-262 Firmware Version 4.43",
)

# Same joint speeds as the BH8-262 defaults, in the finer counts of the BH8-280.
_COUNT_RATIO_280 = 199111 / 17500

BH8_280 = HandModel(
    name="BH8-280",
    finger_counts_max=199111,
    spread_counts_max=35840,
    finger_range_rad=math.radians(140.0),
    spread_range_rad=math.radians(180.0),
    strain_counts_max=4095,
    strain_unloaded_counts=2000,  # seed 001, sec. 3.2: "about 2000" unloaded
    strain_force_n_per_count=2.0 * 9.81 / 2000.0,  # about +-2 kg at the fingertip
    strain_feedback_bytes=2,
    position_feedback_bytes=4,
    temperature_feedback_bytes=1,
    default_close_velocity=round(100 * _COUNT_RATIO_280),
    default_open_velocity=round(100 * _COUNT_RATIO_280),
    default_spread_velocity=round(60 * 35840 / 3150),
    firmware_version="BH8-280 Firmware Version 4.4.3",
)

MODELS: dict[str, HandModel] = {"bh8-262": BH8_262, "bh8-280": BH8_280}


def get_model(model: str | HandModel) -> HandModel:
    if isinstance(model, HandModel):
        return model
    key = model.strip().lower().replace("_", "-")
    if not key.startswith("bh8-"):
        key = "bh8-" + key
    try:
        return MODELS[key]
    except KeyError:
        raise ValueError(
            f"unknown BarrettHand model {model!r}; known models are {', '.join(MODELS)}"
        ) from None


def detect_model(version_text: str) -> HandModel | None:
    """The model named in a firmware banner or VERS answer, or None if it names none."""
    text = version_text.upper()
    if "280" in text or "282" in text:
        return BH8_280
    if "262" in text:
        return BH8_262
    return None
