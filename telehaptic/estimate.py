"""`telehaptic estimate --demo`: the pre-estimation step of seed 001 on the five seed objects.

For each object the emulated fingertip makes a light contact, presses in and out (seed 001,
figure 2) and the C++ Hunt-Crossley estimator runs on the 10 ms samples. The demo prints the
estimated k, lambda and n beside the truth, the stiffness dF/dx where the contact force is
2 N (the number that orders objects whatever their n), the motion-mapping gain k_p of
equation 4 and how long the estimate took to settle.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np

from telehaptic.core import HuntCrossleyEstimator, motion_mapping_gain
from telehaptic.grasp.pre_estimation import stiffness_at_force_n_per_m

SAMPLE_PERIOD_S = 0.01  # the seed's RLS step
REFERENCE_FORCE_N = 2.0  # stiffness compared where the light contact reaches this force

def _grasp_defaults() -> tuple[float, tuple[float, float]]:
    """k_e and the k_p clamp the grasp session uses by default (one source: the config)."""
    from telehaptic.config import Settings

    grasp = Settings().grasp
    low, high = grasp.master.k_p_range
    return grasp.slave.k_e, (low, high)


DEFAULT_K_E, DEFAULT_K_P_RANGE = _grasp_defaults()  # rad/N, rad/m


@dataclass
class ObjectEstimate:
    name: str
    k_true: float
    k_estimated: float
    lam_true: float
    lam_estimated: float
    n_true: float
    n_estimated: float
    stiffness_true_n_per_m: float
    stiffness_estimated_n_per_m: float
    k_p: float
    settle_time_s: float
    samples: int


def pre_contact_trajectory(
    peak_penetration_m: float, duration_s: float = 3.0
) -> tuple[np.ndarray, np.ndarray]:
    """Light contact: press in and out twice, the second press shallower and faster.

    Two different press rates keep x^n and x^n xdot from being collinear, which the estimator
    needs to tell stiffness from damping.
    """
    t = np.arange(0.0, duration_s, SAMPLE_PERIOD_S)
    w_slow, w_fast = 2 * np.pi / duration_s * 2, 2 * np.pi / duration_s * 5.4
    depth = peak_penetration_m / 1.3
    x = depth * ((1 - np.cos(w_slow * t)) / 2 + 0.3 * (1 - np.cos(w_fast * t)) / 2)
    xdot = depth * (w_slow * np.sin(w_slow * t) / 2 + 0.3 * w_fast * np.sin(w_fast * t) / 2)
    return x, xdot


def settle_time_s(history_k: np.ndarray, tolerance: float = 0.05) -> float:
    """Time after which the k estimate stays within `tolerance` of its final value."""
    final = history_k[-1]
    if final == 0.0:
        return float("nan")
    outside = np.flatnonzero(np.abs(history_k / final - 1.0) > tolerance)
    first_inside = 0 if outside.size == 0 else outside[-1] + 1
    return float(first_inside * SAMPLE_PERIOD_S)


def run_demo(
    *,
    estimate_exponent: bool = True,
    fixed_n: float = 1.5,
    noise_n: float = 0.005,
    peak_force_n: float = 2.0,
    k_e: float = DEFAULT_K_E,
    seed: int = 0,
) -> list[ObjectEstimate]:
    from telehaptic.drivers.barretthand.objects import OBJECTS

    rng = np.random.default_rng(seed)
    results = []
    for preset in OBJECTS.values():
        x, xdot = pre_contact_trajectory(preset.penetration_for_force_m(peak_force_n))
        force = np.array([preset.force_n(xi, vi) for xi, vi in zip(x, xdot, strict=True)])
        force = force + rng.normal(0.0, noise_n, force.size) * (force > 0)
        estimator = HuntCrossleyEstimator(n=fixed_n, estimate_exponent=estimate_exponent)
        history = estimator.fit(x, xdot, force, return_history=True)
        stiffness = stiffness_at_force_n_per_m(estimator.k, estimator.n, REFERENCE_FORCE_N)
        # Equation 4 on the effective stiffness, whose unit (N/m) does not depend on n.
        k_p = motion_mapping_gain(k_e, stiffness, *DEFAULT_K_P_RANGE)
        results.append(
            ObjectEstimate(
                name=preset.name,
                k_true=preset.k, k_estimated=estimator.k,
                lam_true=preset.lam, lam_estimated=estimator.lam,
                n_true=preset.n, n_estimated=estimator.n,
                stiffness_true_n_per_m=stiffness_at_force_n_per_m(preset.k, preset.n,
                                                                  REFERENCE_FORCE_N),
                stiffness_estimated_n_per_m=stiffness,
                k_p=k_p,
                settle_time_s=settle_time_s(history[:, 0]),
                samples=estimator.samples,
            )
        )
    return results


def format_table(results: list[ObjectEstimate]) -> str:
    header = (
        f"{'object':<12} {'k true':>10} {'k est':>10} {'lam true':>10} {'lam est':>10} "
        f"{'n true':>6} {'n est':>6} {'dF/dx true':>11} {'dF/dx est':>10} {'k_p':>6} "
        f"{'settle':>7}"
    )
    lines = [header, "-" * len(header)]
    for r in results:
        lines.append(
            f"{r.name:<12} {r.k_true:>10.4g} {r.k_estimated:>10.4g} {r.lam_true:>10.4g} "
            f"{r.lam_estimated:>10.4g} {r.n_true:>6.3f} {r.n_estimated:>6.3f} "
            f"{r.stiffness_true_n_per_m:>9.4g}N/m {r.stiffness_estimated_n_per_m:>8.4g}N/m "
            f"{r.k_p:>6.3f} {r.settle_time_s:>6.2f}s"
        )
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--demo", action="store_true", required=True,
        help="simulate the pre-contact on the five seed objects (the only mode for now)",
    )
    parser.add_argument(
        "--fixed-n", type=float, metavar="N", default=None,
        help="keep the exponent fixed at N as the seed does (default: estimate n online)",
    )
    parser.add_argument("--noise", type=float, default=0.005, metavar="NEWTONS",
                        help="force sensor noise, standard deviation in N (default 0.005)")
    parser.add_argument("--k-e", type=float, default=DEFAULT_K_E, metavar="RAD_PER_N",
                        help="eq. 4 scale k_e from stiffness (N/m) to k_p (finger rad per m of "
                        f"Falcon z); default {DEFAULT_K_E}, as the grasp session")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")


def main(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    results = run_demo(
        estimate_exponent=args.fixed_n is None,
        fixed_n=args.fixed_n if args.fixed_n is not None else 1.5,
        noise_n=args.noise,
        k_e=args.k_e,
    )
    elapsed_s = time.perf_counter() - started
    if args.json:
        json.dump({"objects": [asdict(r) for r in results]}, sys.stdout, indent=2)
        print()
        return 0
    mode = "n estimated online" if args.fixed_n is None else f"n fixed at {args.fixed_n}"
    print(f"Hunt-Crossley pre-estimation, seed 001 objects ({mode}, {SAMPLE_PERIOD_S * 1e3:.0f} ms "
          f"samples, force noise {args.noise} N)")
    print(format_table(results))
    order = [r.name for r in sorted(results, key=lambda r: r.stiffness_estimated_n_per_m)]
    print(f"softest to stiffest by estimate: {', '.join(order)}")
    print(f"(k_p = k_e * dF/dx where the force is {REFERENCE_FORCE_N:.0f} N, "
          f"k_e = {args.k_e} rad/N, "
          f"clamped to {DEFAULT_K_P_RANGE} rad/m; settle = k within 5 % of its final value; "
          f"demo took {elapsed_s * 1e3:.0f} ms)")
    return 0
