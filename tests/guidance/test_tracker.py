"""The tracker against rendered frames whose ground truth comes from the scene geometry."""

from __future__ import annotations

import numpy as np
import pytest
from telehaptic.drivers.camera import PinholeIntrinsics

from telehaptic.guidance.tracker import (
    ColourModel,
    ObjectTracker,
    SalientSegmenter,
    TrackerConfig,
    distance_from_width,
    draw_overlay,
    width_from_distance,
)
from telehaptic.sim.scene import Box, CameraPose, Lighting, Scene

K = PinholeIntrinsics.seed()
WIDTH_M = 0.025
RED = (30, 40, 200)
RED_MODEL = ColourModel(hue_centre=178.0, hue_half_width=10.0, saturation_min=100, value_min=50)
# A thin target (5 mm) so that its sides barely show off-centre: the truth is its top face.
THIN = Box((0.0, 0.0), (WIDTH_M, WIDTH_M, 0.005), RED)
POSES = [
    (0.0, 0.0, 0.10),
    (0.02, 0.01, 0.20),
    (-0.03, 0.02, 0.30),
    (0.011, -0.005, 0.45),
    (0.004, 0.006, 0.07),
]


def segmenters():
    return [pytest.param(RED_MODEL, id="colour"), pytest.param(SalientSegmenter(), id="salient")]


def test_distance_width_pinhole_by_hand():
    # f = 392.522 px, 2.5 cm at 10 cm -> 98.13 px, and back.
    assert width_from_distance(0.10, WIDTH_M, 392.522) == pytest.approx(98.13, abs=0.01)
    assert distance_from_width(98.13, WIDTH_M, 392.522) == pytest.approx(0.10, abs=1e-4)
    with pytest.raises(ValueError, match="positive"):
        distance_from_width(0.0, WIDTH_M, 392.522)


@pytest.mark.parametrize("segmenter", segmenters())
@pytest.mark.parametrize("pose_xyz", POSES)
def test_centre_width_and_distance_match_the_ground_truth(segmenter, pose_xyz):
    scene = Scene(K, THIN, seed=7)
    tracker = ObjectTracker(K, TrackerConfig(WIDTH_M), segmenter)
    pose = CameraPose.looking_down(*pose_xyz)
    truth = scene.truth(pose)
    obs = tracker.update(scene.render(pose))
    assert obs.found and not obs.lost
    assert obs.centre_px == pytest.approx(truth.centre_px, abs=1.5)
    assert obs.width_px == pytest.approx(truth.width_px, abs=2.0)
    assert obs.distance_m == pytest.approx(truth.depth_m, rel=0.05)
    assert obs.confidence > 0.8
    assert not obs.touches_border


@pytest.mark.parametrize("segmenter", segmenters())
def test_tracking_through_lighting_noise_and_clutter(segmenter):
    clutter = [
        Box((0.07, 0.04), (0.015, 0.015, 0.01), (200, 120, 40)),  # blue, smaller
        Box((-0.06, -0.03), (0.012, 0.03, 0.01), (40, 160, 60)),  # green
    ]
    lighting = Lighting(gain_jitter=0.08, pixel_noise=6.0, gradient=0.25)
    scene = Scene(K, THIN, clutter=clutter, lighting=lighting, seed=3)
    tracker = ObjectTracker(K, TrackerConfig(WIDTH_M), segmenter)
    for i in range(30):
        pose = CameraPose.looking_down(0.02 - 0.0015 * i, 0.01, 0.22)
        truth = scene.truth(pose)
        obs = tracker.update(scene.render(pose))
        assert obs.found, i
        assert obs.centre_px == pytest.approx(truth.centre_px, abs=2.0), i


def test_the_track_stays_on_the_target_when_a_bigger_same_colour_object_appears():
    decoy = Box((0.12, 0.0), (0.04, 0.04, 0.005), RED)  # bigger, same colour
    scene = Scene(K, THIN, clutter=[decoy], seed=5)
    tracker = ObjectTracker(K, TrackerConfig(WIDTH_M), RED_MODEL)
    # Acquire with the decoy out of view, then move so that both are seen.
    for x in np.linspace(-0.05, 0.04, 10):
        pose = CameraPose.looking_down(float(x), 0.0, 0.25)
        obs = tracker.update(scene.render(pose))
        assert scene.truth(pose).in_view
        assert obs.centre_px == pytest.approx(scene.truth(pose).centre_px, abs=2.0)


def test_acquisition_picks_the_largest_candidate():
    small_red = Box((0.05, 0.03), (0.012, 0.012, 0.005), RED)
    scene = Scene(K, THIN, clutter=[small_red], seed=1)
    tracker = ObjectTracker(K, TrackerConfig(WIDTH_M), RED_MODEL)
    pose = CameraPose.looking_down(0.02, 0.01, 0.25)
    assert tracker.update(scene.render(pose)).centre_px == pytest.approx(
        scene.truth(pose).centre_px, abs=1.5
    )


@pytest.mark.parametrize("segmenter", segmenters())
def test_loss_is_flagged_when_the_object_leaves_the_view_and_it_is_reacquired(segmenter):
    scene = Scene(K, THIN, seed=2)
    tracker = ObjectTracker(K, TrackerConfig(WIDTH_M), segmenter)
    seen = []
    xs = np.concatenate([np.linspace(0.0, -0.2, 21), np.linspace(-0.2, 0.0, 21)])
    for x in xs:
        pose = CameraPose.looking_down(float(x), 0.0, 0.2)
        obs = tracker.update(scene.render(pose))
        half_width_m = 0.2 * 159.5 / K.fx_px  # the view's half width at the table
        fully_out = abs(x) > half_width_m + WIDTH_M / 2 + 0.002
        if fully_out:
            assert obs.lost and obs.distance_m is None
        seen.append(obs.found)
    assert seen[0] and seen[-1]
    assert not all(seen)
    assert tracker.frames_since_seen == 0


def test_object_half_out_of_view_is_flagged_truncated_with_lower_confidence():
    scene = Scene(K, THIN, seed=2)
    tracker = ObjectTracker(K, TrackerConfig(WIDTH_M), RED_MODEL)
    full = tracker.update(scene.render(CameraPose.looking_down(0.0, 0.0, 0.2)))
    # Camera 7.4 cm to the left: the object's centre projects at the right image edge.
    half = tracker.update(scene.render(CameraPose.looking_down(-0.0813, 0.0, 0.2)))
    assert half.found and half.touches_border and half.width_truncated
    assert half.confidence < full.confidence
    assert half.width_px < full.width_px  # so the distance is only an upper bound
    assert half.distance_m > full.distance_m


def test_frame_of_the_wrong_size_is_rejected():
    tracker = ObjectTracker(K, TrackerConfig(WIDTH_M))
    with pytest.raises(ValueError, match=r"640x480.*320x240"):
        tracker.update(np.zeros((480, 640, 3), np.uint8))


def test_empty_table_is_no_target():
    scene = Scene(K, Box((1.0, 1.0), (0.01, 0.01, 0.01), RED), seed=1)  # far outside the view
    for segmenter in (RED_MODEL, SalientSegmenter()):
        tracker = ObjectTracker(K, TrackerConfig(WIDTH_M), segmenter)
        assert tracker.update(scene.render(CameraPose.looking_down(0, 0, 0.2))).lost


def test_colour_model_wraps_around_hue_zero():
    # Pure red has OpenCV hue 0; a model centred at 178 +- 10 covers 168..179 and 0..8.
    image = np.zeros((4, 4, 3), np.uint8)
    image[0, 0] = (0, 0, 255)  # hue 0
    image[0, 1] = (40, 0, 255)  # hue about 175
    image[0, 2] = (0, 255, 0)  # green: no
    mask = RED_MODEL.mask(image)
    assert mask[0, 0] == 255 and mask[0, 1] == 255 and mask[0, 2] == 0
    also = ColourModel(hue_centre=5.0, hue_half_width=10.0, saturation_min=100, value_min=50)
    assert also.mask(image)[0, 1] == 255


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"hue_centre": 180.0}, "hue centre"),
        ({"hue_half_width": 0.0}, "half width"),
        ({"saturation_min": 300}, "saturation"),
    ],
)
def test_colour_model_validation(kwargs, message):
    base = {"hue_centre": 0.0, "hue_half_width": 10.0, "saturation_min": 50, "value_min": 50}
    base.update(kwargs)
    with pytest.raises(ValueError, match=message):
        ColourModel(**base)


def test_colour_model_round_trips_through_a_dict():
    assert ColourModel.from_dict(RED_MODEL.to_dict()) == RED_MODEL


def test_tracker_needs_a_positive_object_width():
    with pytest.raises(ValueError, match="object width"):
        ObjectTracker(K, TrackerConfig(0.0))


def test_overlay_draws_the_size_cross_and_the_centre_box():
    scene = Scene(K, THIN, seed=1)
    pose = CameraPose.looking_down(0.02, 0.01, 0.2)
    image = scene.render(pose)
    original = image.copy()
    obs = ObjectTracker(K, TrackerConfig(WIDTH_M), RED_MODEL).update(image)
    out = draw_overlay(image, obs, K.centre_px, 6.0, label="centering")
    assert not np.array_equal(out, image)
    assert out is not image
    # Centre box corner at (159.5 - 6, 119.5 - 6) -> (154, 114) (rounded half to even): yellow.
    b, g, r = (int(c) for c in out[114, 154])
    assert g > 200 and r > 200 and b < 100
    # The '+' arm spans the object's width: green at the arm's tip on the horizontal line.
    ox, oy = obs.centre_px
    tip = round(ox + obs.width_px / 2) - 1
    b, g, r = (int(c) for c in out[round(oy), tip])
    assert g > 200 and r < 150
    assert np.array_equal(image, original)  # the input frame is left untouched
