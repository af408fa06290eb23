#!/usr/bin/env python3
"""Reproduce seed 000 figures 7 and 8: divided force guidance vs the potential field.

One axis, target at the origin, start at 100 (figure 7, near) and 1000 (figure 8, far). Divided
force guidance puts a sloped wall (slope k, saturation 10000) on a waypoint a fraction sigma of
the way from the current position to the target; the operator follows it to the waypoint within
one step (constant speed), and the next wall is generated there. The felt force is a sawtooth;
its time average (a running mean over one step period) is compared to the potential-field force
F = zeta x, with zeta chosen, as the seed says a potential field must be, per distance: the full
force 10000 at the start position.

The wall slope k defaults to zeta_near (2 - sigma) / sigma: the slope whose step-averaged force
(k sigma p_i / 2 at the step's mid position p_i (1 - sigma/2)) has the near potential field's
gradient. The same k is used for the far target, as on the joystick the wall is one fixed shape.

Writes <out>/seed000_figures_7_8.json (parameters, closeness metrics, curves), .csv (the curves)
and .png (if matplotlib, the `plots` extra, is installed). Prints the metrics.

    python tools/experiments/seed000_figures_7_8.py [--sigma 0.5] [--slope K] \
        [--out-dir out/seed000]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from telehaptic.guidance.law import DI_MAX, divided_force, potential_field_force, waypoint

SAMPLES_PER_STEP = 200


@dataclass
class Case:
    name: str
    start: float
    sigma: float
    slope: float  # divided wall slope, force units per position unit
    zeta: float  # potential-field gradient
    time: np.ndarray
    position: np.ndarray
    divided: np.ndarray  # felt attraction force (towards the target, positive)
    time_average: np.ndarray
    potential: np.ndarray
    wall_centres: list[float]


def simulate(
    name: str, start: float, sigma: float, slope: float, tolerance_fraction: float = 0.005
) -> Case:
    zeta = DI_MAX / start
    times, positions, forces, centres = [], [], [], []
    current = start
    step = 0
    while current > tolerance_fraction * start:
        centre = waypoint(current, 0.0, sigma)
        centres.append(centre)
        s = np.arange(SAMPLES_PER_STEP) / SAMPLES_PER_STEP
        p = current + (centre - current) * s
        times.append(step + s)
        positions.append(p)
        # The wall's force on the stick is -slope (x - centre): towards the target (negative
        # x direction) while the stick is beyond the waypoint; the attraction is its negative.
        forces.append(np.array([-divided_force(x, centre, slope) for x in p]))
        current = centre
        step += 1
    time = np.concatenate(times)
    position = np.concatenate(positions)
    divided = np.concatenate(forces)
    # Centred running mean over one step period.
    kernel = np.ones(SAMPLES_PER_STEP) / SAMPLES_PER_STEP
    padded = np.concatenate(
        [np.full(SAMPLES_PER_STEP // 2, divided[0]), divided, np.zeros(SAMPLES_PER_STEP // 2)]
    )
    time_average = np.convolve(padded, kernel, mode="same")[
        SAMPLES_PER_STEP // 2 : SAMPLES_PER_STEP // 2 + len(divided)
    ]
    potential = np.array([-potential_field_force(x, 0.0, zeta) for x in position])
    return Case(
        name, start, sigma, slope, zeta, time, position, divided, time_average, potential, centres
    )


def closeness(case: Case) -> dict[str, float]:
    """How close the time-averaged divided force is to the potential-field force."""
    # Leave out the first and last half step, where the running mean runs off the data.
    inner = slice(SAMPLES_PER_STEP // 2, len(case.time) - SAMPLES_PER_STEP // 2)
    avg, pf, pos = case.time_average[inner], case.potential[inner], case.position[inner]
    diff = avg - pf
    slope_fit = float(np.polyfit(pos, avg, 1)[0])
    residual = avg - np.polyval(np.polyfit(pos, avg, 1), pos)
    linear_r2 = 1.0 - float(np.sum(residual**2) / np.sum((avg - avg.mean()) ** 2))
    saturated = case.divided >= DI_MAX - 1e-9
    # The same comparison weighted uniformly over distance rather than time (the approach is
    # geometric, so time is spent mostly close to the target).
    grid = np.linspace(0.05 * case.start, 0.95 * case.start, 200)
    order = np.argsort(case.position)
    average_on_grid = np.interp(grid, case.position[order], case.time_average[order])
    on_grid = average_on_grid - case.zeta * grid
    return {
        "rms_difference_over_distance_of_max_force": float(np.sqrt(np.mean(on_grid**2)) / DI_MAX),
        "rms_difference": float(np.sqrt(np.mean(diff**2))),
        "rms_difference_of_max_force": float(np.sqrt(np.mean(diff**2)) / DI_MAX),
        "max_abs_difference": float(np.max(np.abs(diff))),
        "mean_time_average": float(np.mean(avg)),
        "mean_potential_field": float(np.mean(pf)),
        "ratio_of_means": float(np.mean(avg) / np.mean(pf)),
        "time_average_gradient": slope_fit,
        "potential_field_gradient": case.zeta,
        "time_average_linear_r2": linear_r2,
        "steps": len(case.wall_centres),
        "fraction_of_time_at_max_force": float(np.mean(saturated)),
        # Down to which distance (fraction of the start) the averaged guidance stays strong.
        "average_above_90pct_down_to": float(
            np.min(case.position[case.time_average >= 0.9 * DI_MAX], initial=case.start)
            / case.start
        ),
        "potential_above_90pct_down_to": 0.9,  # zeta x >= 0.9 F_max <=> x >= 0.9 start
    }


def plot(cases: list[Case], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, axes = plt.subplots(1, len(cases), figsize=(6 * len(cases), 4.2))
    for ax, case, number in zip(axes, cases, (7, 8), strict=False):
        x = np.linspace(0.0, case.start, 400)
        for i, centre in enumerate(case.wall_centres[:5]):
            wall = [-divided_force(p, centre, case.slope) for p in x]
            ax.plot(
                x,
                np.maximum(wall, 0.0),
                color="black",
                lw=0.8,
                label="divided forces (first 5)" if i == 0 else None,
            )
        ax.plot(case.position, case.time_average, color="green", lw=2, label="time average")
        ax.plot(case.position, case.potential, color="red", lw=1.5, label="potential field")
        ax.set_title(f"Fig. {number}: {case.name} target, start {case.start:g}, sigma {case.sigma}")
        ax.set_xlabel("position (target at 0)")
        ax.set_ylabel("attraction force (DirectInput units)")
        ax.set_xlim(case.start, 0)  # approach runs right to left, as the operator moves
        ax.set_ylim(0, DI_MAX * 1.05)
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sigma", type=float, default=0.5, help="approach ratio (0 < sigma < 1)")
    parser.add_argument(
        "--slope",
        type=float,
        default=None,
        help="divided wall slope (default: zeta_near (2 - sigma) / sigma)",
    )
    parser.add_argument("--out-dir", type=Path, default=Path("out/seed000"))
    args = parser.parse_args(argv)
    if not 0.0 < args.sigma < 1.0:
        parser.error(f"--sigma must be in (0, 1), got {args.sigma}")
    slope = (
        args.slope if args.slope is not None else (DI_MAX / 100.0) * (2 - args.sigma) / args.sigma
    )
    if not (slope > 0 and math.isfinite(slope)):
        parser.error(f"--slope must be positive, got {slope}")
    cases = [simulate("near", 100.0, args.sigma, slope), simulate("far", 1000.0, args.sigma, slope)]
    args.out_dir.mkdir(parents=True, exist_ok=True)
    stem = args.out_dir / "seed000_figures_7_8"
    metrics = {case.name: closeness(case) for case in cases}
    every = 10  # thin the curves in the JSON
    data = {
        "parameters": {
            "sigma": args.sigma,
            "slope": slope,
            "saturation": DI_MAX,
            "samples_per_step": SAMPLES_PER_STEP,
        },
        "metrics": metrics,
        "curves": {
            case.name: {
                "start": case.start,
                "zeta": case.zeta,
                "wall_centres": case.wall_centres,
                "position": case.position[::every].tolist(),
                "divided": case.divided[::every].tolist(),
                "time_average": case.time_average[::every].tolist(),
                "potential_field": case.potential[::every].tolist(),
            }
            for case in cases
        },
    }
    stem.with_suffix(".json").write_text(json.dumps(data, indent=1) + "\n")
    with stem.with_suffix(".csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            ["case", "time_steps", "position", "divided_force", "time_average", "potential_field"]
        )
        for case in cases:
            for row in zip(
                case.time,
                case.position,
                case.divided,
                case.time_average,
                case.potential,
                strict=True,
            ):
                writer.writerow([case.name, *(f"{v:.6g}" for v in row)])
    plotted = plot(cases, stem.with_suffix(".png"))
    print(f"sigma {args.sigma}, divided wall slope {slope:g}, saturation {DI_MAX}")
    for name, m in metrics.items():
        print(
            f"{name:4s}: time average vs potential field: RMS difference {m['rms_difference']:.0f}"
            f" ({100 * m['rms_difference_of_max_force']:.1f} % of max force over time, "
            f"{100 * m['rms_difference_over_distance_of_max_force']:.1f} % over distance), "
            "ratio of means "
            f"{m['ratio_of_means']:.3f}, gradients {m['time_average_gradient']:.2f} vs "
            f"{m['potential_field_gradient']:.2f}, linear R^2 {m['time_average_linear_r2']:.4f}, "
            f"at max force {100 * m['fraction_of_time_at_max_force']:.0f} % of the time"
        )
    print(
        f"wrote {stem}.json, {stem}.csv"
        + (f", {stem}.png" if plotted else " (no PNG: install the 'plots' extra for matplotlib)")
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
