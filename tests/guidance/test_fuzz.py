"""Fuzzing the guidance inputs: calibration records, device names, frames, observations.
Whatever comes in, the answer is a result or the module's own clear error, never a crash, and
never a wall outside the DirectInput ranges."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from telehaptic.drivers.camera import CameraError, PinholeIntrinsics, v4l2_index

from telehaptic.guidance.calibration import CalibrationError, CameraCalibration
from telehaptic.guidance.controller import ControllerConfig, GuidanceController, TaskState
from telehaptic.guidance.law import CameraToJoystick
from telehaptic.guidance.tracker import ObjectTracker, Observation, SalientSegmenter, TrackerConfig

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**6), 10**6) | st.floats() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner, max_size=6)
    ),
    max_leaves=20,
)
calibration_keys = st.sampled_from(
    ["intrinsics", "distortion", "colour_model", "object_width_m", "source", "extra"]
)
intrinsics_keys = st.sampled_from(["width_px", "height_px", "fx_px", "fy_px", "cx_px", "cy_px"])


@settings(max_examples=100, deadline=None)
@given(
    st.dictionaries(calibration_keys, json_values, max_size=6),
    st.dictionaries(intrinsics_keys, json_values, max_size=6),
)
def test_calibration_records_parse_or_fail_clearly(record, intrinsics):
    if intrinsics:
        record["intrinsics"] = intrinsics
    try:
        calibration = CameraCalibration.from_dict(record)
    except CalibrationError:
        return
    assert calibration.intrinsics.fx_px > 0


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=20) | st.integers(-5, 10**6))
def test_device_names_parse_or_fail_clearly(name):
    try:
        index = v4l2_index(name)
    except CameraError:
        return
    assert index >= 0


SMALL = PinholeIntrinsics.from_diagonal_fov(64, 48, 54.0)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["noise", "blocks", "flat"]))
def test_tracker_survives_arbitrary_frames(seed, kind):
    rng = np.random.default_rng(seed)
    if kind == "noise":
        image = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    elif kind == "flat":
        image = np.full((48, 64, 3), rng.integers(0, 256), dtype=np.uint8)
    else:
        image = np.full((48, 64, 3), 128, dtype=np.uint8)
        for _ in range(rng.integers(1, 5)):
            x, y = rng.integers(0, 64), rng.integers(0, 48)
            image[y : y + rng.integers(1, 30), x : x + rng.integers(1, 30)] = rng.integers(
                0, 256, 3
            )
    tracker = ObjectTracker(SMALL, TrackerConfig(0.025), SalientSegmenter())
    obs = tracker.update(image)
    if obs.found:
        assert 0 <= obs.centre_px[0] <= 63 and 0 <= obs.centre_px[1] <= 47
        assert obs.width_px > 0 and 0 < obs.confidence <= 1
        assert obs.distance_m is not None and obs.distance_m > 0


finite_or_not = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.booleans(),
            finite_or_not,
            finite_or_not,
            st.floats(0, 1),
            st.none() | st.floats(0.001, 2.0) | st.just(math.inf),
            st.booleans(),
            st.floats(-10000, 10000),
            st.floats(-10000, 10000),
        ),
        min_size=1,
        max_size=12,
    )
)
def test_controller_walls_stay_in_range_whatever_it_observes(steps):
    transform = CameraToJoystick.from_arm_geometry(392.5, (1.5e-5, 1.5e-5))
    ctrl = GuidanceController(
        ControllerConfig(centre_px=(159.5, 119.5), transform=transform, centred_frames=1)
    )
    for found, u, v, confidence, distance, truncated, jx, jy in steps:
        obs = Observation(
            found=found,
            centre_px=(u, v),
            width_px=40.0,
            height_px=40.0,
            area_px=1600,
            confidence=confidence,
            distance_m=distance,
            width_truncated=truncated,
        )
        out = ctrl.step(obs, (jx, jy))
        # AxisWall validates its ranges on construction; reaching here means they hold.
        if out.lost:
            assert out.state is TaskState.IDLE and out.x_wall.is_zero and out.y_wall.is_zero
        if not (found and math.isfinite(u) and math.isfinite(v)):
            assert out.lost
