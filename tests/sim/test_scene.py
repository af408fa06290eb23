"""The simulated gripper-camera scene: pose algebra, ground-truth projection, rendering."""

from __future__ import annotations

import numpy as np
import pytest
from telehaptic.drivers.camera import PinholeIntrinsics

from telehaptic.sim.scene import Box, CameraPose, Lighting, Scene, render_chessboard

K = PinholeIntrinsics.seed()
RED = (30, 40, 200)
TARGET = Box((0.0, 0.0), (0.025, 0.025, 0.025), RED)


def test_pose_rejects_a_non_rotation():
    with pytest.raises(ValueError, match="rotation"):
        CameraPose(np.zeros(3), np.diag([1.0, 1.0, -1.0]))  # a reflection, det -1
    with pytest.raises(ValueError, match="rotation"):
        CameraPose(np.zeros(3), 2 * np.eye(3))


def test_looking_down_axes_and_world_to_camera():
    pose = CameraPose.looking_down(0.02, 0.01, 0.2)
    # A point 5 cm right (world +x) of and 17.5 cm below the camera.
    cam = pose.to_camera(np.array([[0.07, 0.01, 0.025]]))[0]
    assert cam == pytest.approx([0.05, 0.0, 0.175])
    # World +y is image up (camera -y).
    cam = pose.to_camera(np.array([[0.02, 0.03, 0.0]]))[0]
    assert cam == pytest.approx([0.0, -0.02, 0.2])


def test_look_at_straight_down_equals_looking_down():
    a = CameraPose.looking_down(0.1, 0.05, 0.3)
    b = CameraPose.look_at((0.1, 0.05, 0.3), (0.1, 0.05, 0.0))
    assert np.allclose(a.rotation, b.rotation)
    with pytest.raises(ValueError, match="parallel"):
        CameraPose.look_at((0, 0, 1), (0, 0, 0), image_up_world=(0, 0, 1))


def test_truth_projection_by_hand():
    scene = Scene(K, TARGET)
    truth = scene.truth(CameraPose.looking_down(0.02, 0.01, 0.2))
    # Top face centre (0, 0, 0.025) in the camera: x = -0.02, y = +0.01, z = 0.175.
    # u = 392.522 * -0.02 / 0.175 + 159.5 = 114.64; v = 392.522 * 0.01 / 0.175 + 119.5 = 141.93.
    assert truth.centre_px == pytest.approx((114.64, 141.93), abs=0.01)
    # Width: the 2.5 cm face at 17.5 cm spans 392.522 * 0.025 / 0.175 = 56.07 px.
    assert truth.width_px == pytest.approx(56.07, abs=0.01)
    assert truth.depth_m == pytest.approx(0.175)
    assert truth.in_view


def test_truth_out_of_view_and_behind():
    scene = Scene(K, TARGET)
    assert not scene.truth(CameraPose.looking_down(0.3, 0.0, 0.2)).in_view
    assert not scene.truth(CameraPose.looking_down(0.0, 0.0, 0.01)).in_view  # below the top face


def test_render_shows_the_target_where_the_truth_says():
    scene = Scene(K, TARGET, lighting=Lighting(pixel_noise=0.0, gain_jitter=0.0))
    pose = CameraPose.looking_down(0.02, 0.01, 0.2)
    image = scene.render(pose)
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    u, v = (round(c) for c in scene.truth(pose).centre_px)
    b, g, r = (int(c) for c in image[v, u])
    assert r > 120 and r > 2 * g and r > 2 * b  # red object
    b, g, r = (int(c) for c in image[10, 300])
    assert abs(b - g) < 40 and abs(g - r) < 40  # greyish table far from it

    # Left edge of the top face: 56 px wide centred at u = 114.6 -> from 86.6 to 142.7.
    def reddish(pixel):
        return int(pixel[2]) > 2 * int(pixel[1])

    assert not reddish(image[142, 84]) and reddish(image[142, 89])
    assert reddish(image[142, 140]) and not reddish(image[142, 145])


def test_noise_changes_frames_but_not_their_content():
    scene = Scene(K, TARGET, seed=4)
    pose = CameraPose.looking_down(0.0, 0.0, 0.2)
    clean = scene.render(pose, noise=False)
    a, b = scene.render(pose), scene.render(pose)
    assert not np.array_equal(a, b)
    assert np.abs(a.astype(int) - clean.astype(int)).mean() < 25


def test_clutter_is_drawn_and_the_nearer_box_occludes():
    blue = Box((0.06, 0.0), (0.02, 0.02, 0.02), (200, 100, 30))
    scene = Scene(K, TARGET, clutter=[blue], lighting=Lighting(pixel_noise=0.0, gain_jitter=0.0))
    pose = CameraPose.looking_down(0.03, 0.0, 0.25)
    image = scene.render(pose)
    u = round(392.522 * 0.03 / 0.23 + 159.5)  # blue box top centre
    assert image[120, u, 0] > 150 and image[120, u, 2] < 100


def test_camera_grazing_the_object_renders_without_error():
    scene = Scene(K, TARGET)
    for height in (0.0255, 0.026, 0.03):  # top face at 2.5 cm: partly clipped by the near plane
        image = scene.render(CameraPose.looking_down(0.005, 0.0, height))
        assert image.shape == (240, 320, 3)


def test_supersample_must_be_positive():
    with pytest.raises(ValueError, match="supersample"):
        Scene(K, TARGET, supersample=0)


def test_chessboard_render_is_detectable():
    import cv2

    image = render_chessboard(K, CameraPose.looking_down(0.0875, 0.0625, 0.42))
    found, corners = cv2.findChessboardCorners(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), (8, 6))
    assert found
    # The first inner corner is the world origin: project it by hand.
    # camera at (0.0875, 0.0625, 0.42): x = -0.0875, y = +0.0625 -> u = 77.7, v = 177.9.
    uv = corners.reshape(-1, 2)
    nearest = uv[np.argmin(np.hypot(uv[:, 0] - 77.7, uv[:, 1] - 177.9))]
    assert nearest == pytest.approx((77.7, 177.9), abs=1.0)
