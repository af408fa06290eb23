"""`telehaptic calibrate hand`: the strain gauges' S0 and k_f (seed 001, eq. 6).

1. Zero: with nothing touching the fingers, the mean of `--zero-samples` readings per finger is
   S0 (the seed: "about 2000" unloaded).
2. Gain: for each finger and each reference load, the fingertip is loaded (a weight hung on it,
   or pressed against a load cell) and the strain read; k_f is the least-squares slope through
   S0 (`StrainCalibration.with_gain_from_loads`). The operator types the reference force at the
   prompt. With `--sim` the emulator plays both parts: the finger closes on the held object to
   each load and the emulator's true contact force is the reference reading (a load cell).
3. With `--config FILE` the results go into [grasp.slave] strain_zero_counts and
   strain_k_f_n_per_count.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from .calibration import StrainCalibration
from .models import FINGERS

DEFAULT_LOADS_N = (1.0, 3.0, 6.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", default="serial:///dev/ttyUSB2?baud=38400",
                        help="the hand's serial URL (default %(default)s)")
    parser.add_argument("--model", default=None, choices=("bh8-262", "bh8-280"),
                        help="hand model (default: detect from the firmware)")
    parser.add_argument("--sim", action="store_true",
                        help="calibrate the emulated hand (a tennis ball as the load)")
    parser.add_argument("--loads", default=",".join(f"{load:g}" for load in DEFAULT_LOADS_N),
                        help="reference loads in N, comma separated (default %(default)s)")
    parser.add_argument("--zero-samples", type=int, default=10,
                        help="unloaded readings averaged for S0 (default %(default)s)")
    parser.add_argument("--config", metavar="FILE",
                        help="write S0 and k_f into this config file ([grasp.slave])")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _parse_loads(text: str) -> list[float]:
    try:
        loads = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise SystemExit(f"calibrate hand: --loads must be numbers in N, got {text!r}") from None
    if not loads or min(loads) <= 0:
        raise SystemExit(f"calibrate hand: --loads must be positive forces in N, got {text!r}")
    return loads


def main(args: argparse.Namespace) -> int:
    from . import Emulator, connect

    loads = _parse_loads(args.loads)
    emulator = None
    url = args.port
    if args.sim:
        emulator = Emulator(object_name="tennis_ball", model=args.model or "bh8-280")
        url = emulator.serve_pty()
    try:
        with connect(url, model=args.model) as hand:
            hand.initialize()
            hand.open_fingers()
            log = sys.stderr if args.json else sys.stdout
            print(f"{hand.model.name}: zeroing the strain gauges, nothing may touch the fingers",
                  file=log)
            nominal = StrainCalibration.nominal(hand.model)
            calibration = nominal.with_zero_from_samples(
                [hand.strain_counts() for _ in range(args.zero_samples)]
            )
            for finger in FINGERS:
                strains, forces = [], []
                for load in loads:
                    if emulator is not None:
                        force = _sim_load(hand, emulator, finger, load)
                    else:
                        answer = input(f"load finger {finger}'s tip with about {load:g} N, then "
                                       "type the reference force in N (Enter = as asked): ")
                        force = float(answer) if answer.strip() else load
                    strains.append(float(hand.strain_counts()[finger]))
                    forces.append(force)
                    print(f"  finger {finger}: {force:.3f} N -> strain {strains[-1]:.0f}",
                          file=log)
                    if emulator is not None:
                        hand.open_fingers(finger)
                calibration = calibration.with_gain_from_loads(finger, strains, forces)
            hand.open_fingers()
    finally:
        if emulator is not None:
            emulator.close()
    zero = [round(calibration.zero_counts[f], 2) for f in FINGERS]
    gain = [calibration.gain_n_per_count[f] for f in FINGERS]
    result = {"strain_zero_counts": zero, "strain_k_f_n_per_count": gain}
    if emulator is not None:
        truth = emulator.truth()
        result["true_zero_counts"] = [truth.strain_zero_counts[f] for f in FINGERS]
        result["true_k_f_n_per_count"] = [truth.strain_gain_n_per_count[f] for f in FINGERS]
    if args.config:
        from telehaptic.config import update_config_file

        update_config_file(args.config, "grasp.slave", {
            "strain_zero_counts": zero, "strain_k_f_n_per_count": gain})
        result["written_to"] = args.config
    if args.json:
        print(json.dumps(result))
    else:
        for finger, s0, k_f in zip(FINGERS, zero, gain, strict=True):
            print(f"finger {finger}: S0 = {s0:.1f} counts, k_f = {k_f:.5f} N/count")
        if args.config:
            print(f"written to {args.config} [grasp.slave]")
    return 0


def _sim_load(hand, emulator, finger: int, load_n: float) -> float:
    """Close one finger on the held object until the emulator's contact force reaches the load;
    the emulator's true force is the reference reading (a load cell)."""
    hand.open_fingers(finger)
    step_counts = 200
    deadline = time.monotonic() + 30.0
    while emulator.truth().contact_forces_n[finger] < load_n:
        if time.monotonic() > deadline:
            raise RuntimeError(f"finger {finger} did not reach {load_n} N on the emulated object")
        hand.incremental_close(finger, step_counts)
        force = emulator.truth().contact_forces_n[finger]
        if force > 0:
            step_counts = 20 if force > 0.7 * load_n else 60
    return emulator.truth().contact_forces_n[finger]
