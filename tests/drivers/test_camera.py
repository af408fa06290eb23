"""Camera capture: intrinsics from the field of view, device naming, OpenCV capture over a real
video stream (an MJPG file through the same OpenCVCamera code path), the synthetic camera."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from telehaptic.drivers.camera import (
    CameraError,
    OpenCVCamera,
    PinholeIntrinsics,
    SyntheticCamera,
    v4l2_index,
)


def test_seed_camera_focal_length_from_diagonal_fov():
    k = PinholeIntrinsics.seed()
    # 320x240 has a 400 px diagonal; half of it over tan(54/2 deg) = 200 / 0.50953 = 392.52 px.
    assert k.fx_px == pytest.approx(392.522, abs=1e-3)
    assert k.fy_px == k.fx_px
    assert k.centre_px == (159.5, 119.5)  # pixel centres at integers: (320 - 1) / 2


def test_intrinsics_scale_to_another_resolution_keeps_the_field_of_view():
    k = PinholeIntrinsics.seed().scaled(640, 480)
    assert k.fx_px == pytest.approx(2 * 392.522, abs=1e-3)
    assert k.centre_px == (319.5, 239.5)
    direct = PinholeIntrinsics.from_diagonal_fov(640, 480, 54.0)
    assert k.fx_px == pytest.approx(direct.fx_px)


@pytest.mark.parametrize("fov", [0.0, 180.0, -5.0])
def test_field_of_view_out_of_range_is_rejected(fov):
    with pytest.raises(ValueError, match="field of view"):
        PinholeIntrinsics.from_diagonal_fov(320, 240, fov)


def test_intrinsics_reject_bad_size_and_focal():
    with pytest.raises(ValueError, match="image size"):
        PinholeIntrinsics(0, 240, 100.0, 100.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="focal"):
        PinholeIntrinsics(320, 240, -1.0, 100.0, 0.0, 0.0)


@pytest.mark.parametrize(("name", "index"), [("/dev/video3", 3), ("video0", 0), ("12", 12), (2, 2)])
def test_v4l2_device_names(name, index):
    assert v4l2_index(name) == index


@pytest.mark.parametrize("name", ["/dev/ttyUSB0", "camera", "/dev/video", -1])
def test_bad_v4l2_device_names_are_named_in_the_error(name):
    with pytest.raises(CameraError, match=r"camera|V4L2"):
        v4l2_index(name)


def test_missing_v4l2_device_is_a_clear_error():
    with pytest.raises(CameraError, match=r"cannot open camera /dev/video63"):
        OpenCVCamera("/dev/video63")


def test_bad_mode_is_rejected_before_opening():
    with pytest.raises(CameraError, match="resolution"):
        OpenCVCamera("/dev/video0", width_px=0)
    with pytest.raises(CameraError, match="frame rate"):
        OpenCVCamera("/dev/video0", rate_hz=0.0)
    with pytest.raises(CameraError, match="backend"):
        OpenCVCamera("/dev/video0", backend="gstreamer-please")


def _write_video(path, frames: int, size=(320, 240)):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, size)
    assert writer.isOpened()
    for i in range(frames):
        image = np.full((size[1], size[0], 3), 40 * i, dtype=np.uint8)
        cv2.putText(image, str(i), (10, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
        writer.write(image)
    writer.release()


def test_opencv_capture_reads_frames_then_reports_end_of_stream(tmp_path):
    video = tmp_path / "clip.avi"
    _write_video(video, 3)
    clock = iter([1.0, 2.0, 3.0])
    with OpenCVCamera(str(video), backend="any", clock=lambda: next(clock)) as camera:
        frames = [camera.read() for _ in range(3)]
        assert [f.sequence for f in frames] == [0, 1, 2]
        assert [f.timestamp_s for f in frames] == [1.0, 2.0, 3.0]
        assert all(f.image.shape == (240, 320, 3) and f.image.dtype == np.uint8 for f in frames)
        # The frames are the ones written (mean brightness grows by about 40 per frame).
        means = [float(f.image.mean()) for f in frames]
        assert means[0] < means[1] < means[2]
        with pytest.raises(CameraError, match="delivered no frame"):
            camera.read()
    with pytest.raises(CameraError, match="closed"):
        camera.read()


def test_opencv_capture_rejects_a_stream_of_the_wrong_size(tmp_path):
    video = tmp_path / "big.avi"
    _write_video(video, 1, size=(640, 480))
    with (
        OpenCVCamera(str(video), backend="any") as camera,
        pytest.raises(CameraError, match=r"shape \(480, 640, 3\).*320x240"),
    ):
        camera.read()


def test_synthetic_camera_timestamps_follow_the_frame_period():
    images = [np.full((240, 320, 3), i, dtype=np.uint8) for i in range(3)]
    source = iter(images)
    camera = SyntheticCamera(lambda: next(source), rate_hz=30.0, start_time_s=10.0)
    frames = [camera.read() for _ in range(3)]
    assert [f.sequence for f in frames] == [0, 1, 2]
    assert [f.timestamp_s for f in frames] == pytest.approx([10.0, 10.0 + 1 / 30, 10.0 + 2 / 30])
    assert frames[2].image is images[2]
    camera.close()
    with pytest.raises(CameraError, match="closed"):
        camera.read()


@pytest.mark.parametrize(
    ("image", "message"),
    [
        (np.zeros((240, 320), dtype=np.uint8), r"shape \(240, 320\)"),
        (np.zeros((240, 320, 3), dtype=np.float32), "dtype float32"),
        ([[0]], "list"),
    ],
)
def test_synthetic_camera_names_a_bad_frame(image, message):
    camera = SyntheticCamera(lambda: image)
    with pytest.raises(CameraError, match=message):
        camera.read()


def test_pinhole_matrix_projects_like_the_formula():
    k = PinholeIntrinsics.seed()
    point = np.array([0.01, -0.02, 0.25])
    uvw = k.matrix() @ point
    assert uvw[0] / uvw[2] == pytest.approx(k.fx_px * 0.01 / 0.25 + 159.5)
    assert uvw[1] / uvw[2] == pytest.approx(k.fy_px * -0.02 / 0.25 + 119.5)
    assert math.isclose(k.focal_px, k.fx_px)
