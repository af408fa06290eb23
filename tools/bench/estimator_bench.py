"""Speed of the Hunt-Crossley estimator: C++ `fit` against the numpy reference, in one run.

    python tools/bench/estimator_bench.py [--samples N]

Prints, for the fixed-exponent (seed) and estimated-exponent estimators:
- per-sample cost of `fit` (one C++ call over a recording) and of the numpy reference, and their
  ratio (the issue asks for at least 50x);
- per-sample cost of the C++ update itself in ns, from a long `fit` (the loop overhead around
  `update` is a few instructions), and how many three-finger updates fit in a 1 ms tick;
- per-call cost of `update()` from Python, for contrast (binding overhead dominates).
Figures are medians over repeats; the machine is shared, so read the ratios, not the absolutes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "core"))
from hunt_crossley_reference import (
    pre_contact,
    reference_estimated_exponent,
    reference_fixed_exponent,
)

from telehaptic.core import HuntCrossleyEstimator


def recording(samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x, xdot = pre_contact(samples)
    force = 2e4 * x**1.5 + 2e3 * x**1.5 * xdot
    return x, xdot, force


def median_seconds(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000, help="samples for the comparison")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    x, xdot, force = recording(args.samples)
    long_x, long_xdot, long_force = (np.tile(a, 500) for a in (x, xdot, force))
    print(f"Hunt-Crossley estimator speed ({args.samples} samples vs numpy; "
          f"{long_x.size} samples for the C++ update cost)")
    for label, estimate_exponent, reference in (
        ("fixed n (seed eq. 3)", False, lambda: reference_fixed_exponent(x, xdot, force, 1.5)),
        ("estimated n", True, lambda: reference_estimated_exponent(x, xdot, force, 1.5)),
    ):
        def cpp_fit(a=x, b=xdot, c=force, flag=estimate_exponent):
            HuntCrossleyEstimator(n=1.5, estimate_exponent=flag).fit(a, b, c)

        cpp_s = median_seconds(cpp_fit, args.repeats)
        numpy_s = median_seconds(reference, max(1, args.repeats // 2))
        long_s = median_seconds(
            lambda flag=estimate_exponent: HuntCrossleyEstimator(
                n=1.5, estimate_exponent=flag
            ).fit(long_x, long_xdot, long_force),
            args.repeats,
        )
        estimator = HuntCrossleyEstimator(n=1.5, estimate_exponent=estimate_exponent)
        python_calls = 20000
        started = time.perf_counter()
        samples = list(zip(x.tolist(), xdot.tolist(), force.tolist(), strict=True))
        for i in range(python_calls):
            estimator.update(*samples[i % len(samples)])
        python_s = (time.perf_counter() - started) / python_calls
        update_ns = long_s / long_x.size * 1e9
        print(f"\n{label}")
        print(f"  fit, C++:           {cpp_s / x.size * 1e9:10.1f} ns/sample")
        print(f"  numpy reference:    {numpy_s / x.size * 1e9:10.1f} ns/sample")
        print(f"  speed-up:           {numpy_s / cpp_s:10.0f}x   (required: >= 50x)")
        print(f"  C++ update:         {update_ns:10.1f} ns/sample -> three fingers use "
              f"{3 * update_ns / 1e6 * 100:.4f} % of a 1 ms tick")
        print(f"  update() from Python: {python_s * 1e9:8.0f} ns/call (binding overhead)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
