"""Calibration: intrinsics from rendered chessboard views with known intrinsics, from the field of
view, the colour model from a sample frame, and the calibration record's round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest
from telehaptic.drivers.camera import PinholeIntrinsics

from telehaptic.guidance.calibration import (
    CalibrationError,
    CameraCalibration,
    colour_model_from_sample,
    intrinsics_from_chessboard,
    intrinsics_from_fov,
)
from telehaptic.guidance.tracker import ObjectTracker, TrackerConfig
from telehaptic.sim.scene import Box, CameraPose, Scene, render_chessboard

K = PinholeIntrinsics.seed()
BOARD_CENTRE = (0.0875, 0.0625, 0.0)  # centre of the 8x6 inner-corner board with 2.5 cm squares
VIEWS = [
    ((0.0875, 0.0625, 0.42), (0.0, 1.0, 0.0)),
    ((0.2, 0.0625, 0.40), (0.3, 1.0, 0.0)),
    ((0.0, 0.0, 0.42), (-0.3, 1.0, 0.0)),
    ((0.1, 0.2, 0.4), (0.0, 1.0, 0.2)),
    ((-0.02, 0.15, 0.43), (0.5, 1.0, 0.0)),
    # Strongly oblique views: they pin the focal length down (fronto-parallel views cannot
    # tell a longer lens from a farther board).
    ((0.3, 0.06, 0.33), (0.0, 1.0, 0.0)),
    ((-0.12, 0.06, 0.33), (0.2, 1.0, 0.0)),
    ((0.09, -0.15, 0.33), (0.0, 1.0, 0.0)),
    ((0.09, 0.28, 0.33), (-0.2, 1.0, 0.0)),
]


def board_views(intrinsics=K):
    return [
        render_chessboard(intrinsics, CameraPose.look_at(eye, BOARD_CENTRE, up), (8, 6), 0.025)
        for eye, up in VIEWS
    ]


def test_fov_intrinsics_are_the_seed_camera():
    k = intrinsics_from_fov(320, 240, 54.0)
    assert k.focal_px == pytest.approx(392.522, abs=1e-3)


def test_chessboard_recovers_the_rendering_intrinsics():
    result = intrinsics_from_chessboard(board_views(), (8, 6), 0.025)
    assert result.views_used == len(VIEWS)
    assert result.intrinsics.fx_px == pytest.approx(K.fx_px, rel=0.01)
    assert result.intrinsics.fy_px == pytest.approx(K.fy_px, rel=0.01)
    assert result.intrinsics.cx_px == pytest.approx(K.cx_px, abs=4.0)
    assert result.intrinsics.cy_px == pytest.approx(K.cy_px, abs=4.0)
    assert result.rms_reprojection_px < 0.5


def test_chessboard_distinguishes_another_lens():
    wide = PinholeIntrinsics.from_diagonal_fov(320, 240, 70.0)  # f = 200 / tan 35 deg = 285.6 px
    result = intrinsics_from_chessboard(board_views(wide), (8, 6), 0.025)
    assert result.intrinsics.focal_px == pytest.approx(wide.focal_px, rel=0.01)


def test_too_few_chessboard_views_is_a_clear_error():
    blank = np.full((240, 320, 3), 128, np.uint8)
    with pytest.raises(CalibrationError, match=r"found in 1 of 3 images; at least 3"):
        intrinsics_from_chessboard([board_views()[0], blank, blank], (8, 6), 0.025)
    with pytest.raises(CalibrationError, match="no calibration images"):
        intrinsics_from_chessboard([], (8, 6), 0.025)
    with pytest.raises(CalibrationError, match="square size"):
        intrinsics_from_chessboard(board_views(), (8, 6), 0.0)


def test_chessboard_views_of_mixed_sizes_are_rejected():
    views = board_views()
    views[2] = np.zeros((480, 640, 3), np.uint8)
    with pytest.raises(CalibrationError, match="image 2 is 640x480"):
        intrinsics_from_chessboard(views, (8, 6), 0.025)


@pytest.mark.parametrize(
    ("colour", "hue"),
    [((30, 40, 200), None), ((200, 120, 40), 105.0), ((40, 170, 60), 55.4)],
    ids=["red", "blue", "green"],
)
def test_colour_model_from_a_sample_frame_tracks_the_target(colour, hue):
    target = Box((0.0, 0.0), (0.025, 0.025, 0.01), colour)
    decoy_colour = (40, 170, 60) if colour != (40, 170, 60) else (30, 40, 200)
    scene = Scene(K, target, clutter=[Box((0.06, 0.03), (0.03, 0.03, 0.01), decoy_colour)], seed=9)
    pose = CameraPose.looking_down(0.0, 0.0, 0.2)
    truth = scene.truth(pose)
    u, v = (round(c) for c in truth.centre_px)
    model = colour_model_from_sample(scene.render(pose), (u - 40, v - 40, 80, 80))
    if hue is not None:
        assert model.hue_centre == pytest.approx(hue, abs=6.0)
    else:  # red straddles hue 0/180
        assert min(model.hue_centre, 180 - model.hue_centre) < 8.0
    tracker = ObjectTracker(K, TrackerConfig(0.025), model)
    # The larger decoy of another colour is in view and must be ignored.
    moved = CameraPose.looking_down(0.02, 0.01, 0.22)
    obs = tracker.update(scene.render(moved))
    assert obs.found
    assert obs.centre_px == pytest.approx(scene.truth(moved).centre_px, abs=2.0)


def test_colour_sample_errors_name_the_problem():
    grey = np.full((240, 320, 3), 150, np.uint8)
    with pytest.raises(CalibrationError, match="too few coloured pixels"):
        colour_model_from_sample(grey, (10, 10, 50, 50))
    with pytest.raises(CalibrationError, match="not inside the 320x240 frame"):
        colour_model_from_sample(grey, (300, 10, 50, 50))


def test_calibration_record_round_trip(tmp_path):
    scene = Scene(K, Box((0.0, 0.0), (0.025, 0.025, 0.01), (30, 40, 200)), seed=1)
    model = colour_model_from_sample(
        scene.render(CameraPose.looking_down(0, 0, 0.2)), (120, 80, 80, 80)
    )
    record = CameraCalibration(
        intrinsics=K,
        distortion=(0.01, -0.02, 0.0, 0.0, 0.0),
        colour_model=model,
        object_width_m=0.025,
        source="chessboard",
        extra={"rms_px": 0.12},
    )
    path = tmp_path / "camera.json"
    record.save(path)
    loaded = CameraCalibration.load(path)
    assert loaded == record
    assert json.loads(path.read_text())["intrinsics"]["fx_px"] == pytest.approx(K.fx_px)


def test_malformed_calibration_files_are_named(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        CameraCalibration.load(path)
    path.write_text(json.dumps({"distortion": []}))
    with pytest.raises(CalibrationError, match="lacks the field 'intrinsics'"):
        CameraCalibration.load(path)
    data = CameraCalibration(intrinsics=K).to_dict()
    data["intrinsics"]["fx_px"] = -3
    path.write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="focal"):
        CameraCalibration.load(path)
    path.write_text("[1, 2]")
    with pytest.raises(CalibrationError, match="JSON object"):
        CameraCalibration.load(path)
