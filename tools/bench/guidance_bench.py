"""Time per camera frame of the guidance vision and law, against the 33 ms frame budget.

    python tools/bench/guidance_bench.py [--frames N] [--repeats R] [--threads T]

Frames are pre-rendered from the simulated scene (target, two clutter boxes, lighting noise)
along a centering-then-approaching camera path, at 320x240 (the seed camera) and 640x480.
Measured per frame, mean over the frames, median (and best) over repeats, OpenCV limited to
`--threads` threads (default 1: the budget is for one core):

  floor      cv2.cvtColor BGR -> HSV of the frame: the least colour work a tracker can do
  colour     ObjectTracker.update with the calibrated colour model
  salient    ObjectTracker.update with the colour-free salient-blob segmenter
  pipeline   GuidancePipeline.process (colour tracker + controller -> two walls) and the two
             walls turned into SideWinder Conditions: frame in, HID-ready parameters out
  law        GuidanceController.step alone (from a ready observation)

Printed in milliseconds, as a fraction of the 33.3 ms frame period, and as a ratio to the floor
measured in the same run (the machine is shared; read the ratios).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import cv2
import numpy as np
from telehaptic.drivers.camera import PinholeIntrinsics

from telehaptic.guidance.controller import ControllerConfig, GuidanceController, GuidancePipeline
from telehaptic.guidance.law import CameraToJoystick, to_condition
from telehaptic.guidance.tracker import ColourModel, ObjectTracker, SalientSegmenter, TrackerConfig
from telehaptic.sim.scene import Box, CameraPose, Scene

FRAME_PERIOD_MS = 1000.0 / 30.0
RED_MODEL = ColourModel(hue_centre=178.0, hue_half_width=10.0, saturation_min=100, value_min=50)


def frames_for(intrinsics: PinholeIntrinsics, count: int) -> list[np.ndarray]:
    scene = Scene(
        intrinsics,
        Box((0.0, 0.0), (0.025, 0.025, 0.025), (30, 40, 200)),
        clutter=[
            Box((0.09, 0.06), (0.015, 0.015, 0.015), (200, 120, 40)),
            Box((-0.07, -0.05), (0.012, 0.03, 0.01), (40, 160, 60)),
        ],
        seed=1,
    )
    frames = []
    for i in range(count):
        s = i / max(1, count - 1)
        lateral = max(0.0, 1.0 - 2.0 * s)  # centre during the first half, then descend
        height = 0.30 - 0.20 * max(0.0, 2.0 * s - 1.0)
        pose = CameraPose.looking_down(0.04 * lateral, -0.03 * lateral, height)
        frames.append(scene.render(pose))
    return frames


def per_frame_ms(
    work: Callable[[np.ndarray], object], frames: list[np.ndarray], repeats: int
) -> tuple[float, float]:
    """(median, best) over the repeats of the mean time per frame, ms."""
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        for frame in frames:
            work(frame)
        runs.append((time.perf_counter() - start) * 1000.0 / len(frames))
    return statistics.median(runs), min(runs)


def bench_resolution(width: int, height: int, frames_n: int, repeats: int) -> dict[str, object]:
    k = PinholeIntrinsics.seed().scaled(width, height)
    frames = frames_for(k, frames_n)
    transform = CameraToJoystick.from_arm_geometry(k.focal_px, (1.5e-5, 1.5e-5))
    config = ControllerConfig(centre_px=k.centre_px, transform=transform)

    def colour_tracker() -> ObjectTracker:
        return ObjectTracker(k, TrackerConfig(0.025), RED_MODEL)

    tracker_c = colour_tracker()
    tracker_s = ObjectTracker(k, TrackerConfig(0.025), SalientSegmenter())
    pipeline = GuidancePipeline(colour_tracker(), GuidanceController(config))

    def full(frame: np.ndarray) -> None:
        out = pipeline.process(frame, (0.0, 0.0), (0.0, 0.0))
        to_condition(out.x_wall)
        to_condition(out.y_wall)

    observations = [colour_tracker().update(f) for f in frames]
    controller = GuidanceController(config)
    obs_iter = {id(f): o for f, o in zip(frames, observations, strict=True)}

    results = {
        "floor": per_frame_ms(lambda f: cv2.cvtColor(f, cv2.COLOR_BGR2HSV), frames, repeats),
        "colour": per_frame_ms(tracker_c.update, frames, repeats),
        "salient": per_frame_ms(tracker_s.update, frames, repeats),
        "pipeline": per_frame_ms(full, frames, repeats),
        "law": per_frame_ms(
            lambda f: controller.step(obs_iter[id(f)], (0.0, 0.0)), frames, repeats
        ),
    }
    found = sum(o.found for o in observations)
    results["found_fraction"] = found / len(frames)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1, help="OpenCV threads (default 1)")
    args = parser.parse_args(argv)
    cv2.setNumThreads(args.threads)
    print(
        f"guidance per-frame cost, {args.frames} frames x {args.repeats} repeats, "
        f"OpenCV threads {cv2.getNumThreads()}, frame budget {FRAME_PERIOD_MS:.1f} ms"
    )
    for width, height in ((320, 240), (640, 480)):
        r = bench_resolution(width, height, args.frames, args.repeats)
        floor, floor_best = r["floor"]
        print(f"{width}x{height} (target found in {100 * r['found_fraction']:.0f} % of frames):")
        print("  stage      median ms  % of frame  x floor   best ms  x floor(best)")
        for name in ("floor", "colour", "salient", "pipeline", "law"):
            ms, best = r[name]
            print(
                f"  {name:9s} {ms:9.3f}  {100 * ms / FRAME_PERIOD_MS:9.1f}  {ms / floor:7.1f}"
                f"  {best:8.3f}  {best / floor_best:8.1f}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
