"""Camera calibration for guidance: intrinsics and the target's colour model.

- `intrinsics_from_fov`: square pixels, centred principal point, focal length from the diagonal
  field of view (the seed camera: 54 degrees at 320x240 -> f = 200 / tan 27 deg = 392.5 px).
- `intrinsics_from_chessboard`: OpenCV's chessboard detection + `calibrateCamera` over several
  views; reports the RMS reprojection error and the distortion coefficients.
- `colour_model_from_sample`: the target's HSV box from a sample frame and a region around it.
- `CameraCalibration`: all of it as one JSON-serialisable record.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from telehaptic.drivers.camera import PinholeIntrinsics
from telehaptic.guidance.tracker import ColourModel


class CalibrationError(ValueError):
    """Calibration input was unusable; the message says which and why."""


def intrinsics_from_fov(
    width_px: int, height_px: int, diagonal_fov_deg: float
) -> PinholeIntrinsics:
    return PinholeIntrinsics.from_diagonal_fov(width_px, height_px, diagonal_fov_deg)


@dataclass(frozen=True)
class ChessboardCalibration:
    intrinsics: PinholeIntrinsics
    distortion: tuple[float, ...]  # OpenCV's (k1, k2, p1, p2, k3)
    rms_reprojection_px: float
    views_used: int


def intrinsics_from_chessboard(
    images_bgr: Sequence[np.ndarray],
    inner_corners: tuple[int, int],
    square_m: float,
    min_views: int = 3,
    fix_k3: bool = True,
) -> ChessboardCalibration:
    """Calibrate from views of a flat chessboard with `inner_corners` = (columns, rows).

    `fix_k3` keeps the sixth-order radial term at zero: a webcam lens does not need it, and with
    a handful of views it trades off against the focal length.
    """
    if square_m <= 0:
        raise CalibrationError(f"chessboard square size must be positive, got {square_m} m")
    if not images_bgr:
        raise CalibrationError("no calibration images given")
    cols, rows = inner_corners
    board = np.zeros((rows * cols, 3), np.float32)
    board[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    shape = images_bgr[0].shape[:2]
    object_points, image_points = [], []
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    for index, image in enumerate(images_bgr):
        if image.shape[:2] != shape:
            raise CalibrationError(
                f"calibration image {index} is {image.shape[1]}x{image.shape[0]}, "
                f"the first is {shape[1]}x{shape[0]}: all views must share one resolution"
            )
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        found, corners = cv2.findChessboardCorners(grey, (cols, rows))
        if not found:
            continue
        corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), criteria)
        object_points.append(board)
        image_points.append(corners)
    if len(image_points) < min_views:
        raise CalibrationError(
            f"the {cols}x{rows} chessboard was found in {len(image_points)} of "
            f"{len(images_bgr)} images; at least {min_views} views are needed"
        )
    h, w = shape
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms, matrix, distortion, _, _ = cv2.calibrateCamera(
        object_points, image_points, (w, h), None, None, flags=flags
    )
    intrinsics = PinholeIntrinsics(
        width_px=w,
        height_px=h,
        fx_px=float(matrix[0, 0]),
        fy_px=float(matrix[1, 1]),
        cx_px=float(matrix[0, 2]),
        cy_px=float(matrix[1, 2]),
    )
    return ChessboardCalibration(
        intrinsics=intrinsics,
        distortion=tuple(float(d) for d in np.ravel(distortion)),
        rms_reprojection_px=float(rms),
        views_used=len(image_points),
    )


def colour_model_from_sample(
    image_bgr: np.ndarray,
    roi: tuple[int, int, int, int],
    hue_margin: float = 6.0,
    min_saturation: int = 60,
) -> ColourModel:
    """The target's colour from the pixels of `roi` = (x, y, w, h) around it in a sample frame.

    Only the saturated pixels inside the ROI count (the table around the object is greyish);
    the hue centre is their circular mean, the half width covers 95 % of them plus a margin;
    saturation and value floors sit below the object's darkest lit face.
    """
    x, y, w, h = roi
    ih, iw = image_bgr.shape[:2]
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > iw or y + h > ih:
        raise CalibrationError(f"colour sample region {roi} is not inside the {iw}x{ih} frame")
    hsv = cv2.cvtColor(image_bgr[y : y + h, x : x + w], cv2.COLOR_BGR2HSV).reshape(-1, 3)
    saturated = hsv[hsv[:, 1] >= min_saturation]
    if len(saturated) < max(10, 0.05 * len(hsv)):
        raise CalibrationError(
            f"the sample region {roi} holds too few coloured pixels ({len(saturated)} of "
            f"{len(hsv)} with saturation >= {min_saturation}): is the target inside it, and "
            "is it coloured? Use the salient tracker for a grey target."
        )
    angle = saturated[:, 0].astype(float) * (2 * math.pi / 180.0)
    mean_angle = math.atan2(np.sin(angle).mean(), np.cos(angle).mean())
    hue_centre = (mean_angle * 180.0 / (2 * math.pi)) % 180.0
    deviation = (saturated[:, 0].astype(float) - hue_centre + 90.0) % 180.0 - 90.0
    half_width = float(np.percentile(np.abs(deviation), 95)) + hue_margin
    sat_floor = int(max(min_saturation, 0.5 * np.percentile(saturated[:, 1], 5)))
    val_floor = int(0.5 * np.percentile(saturated[:, 2], 5))
    return ColourModel(
        hue_centre=float(round(hue_centre, 2)) % 180.0,
        hue_half_width=float(min(90.0, half_width)),
        saturation_min=sat_floor,
        value_min=val_floor,
    )


@dataclass
class CameraCalibration:
    intrinsics: PinholeIntrinsics
    distortion: tuple[float, ...] = ()
    colour_model: ColourModel | None = None
    object_width_m: float | None = None
    source: str = "fov"  # "fov" or "chessboard"
    extra: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        k = self.intrinsics
        return {
            "intrinsics": {
                "width_px": k.width_px,
                "height_px": k.height_px,
                "fx_px": k.fx_px,
                "fy_px": k.fy_px,
                "cx_px": k.cx_px,
                "cy_px": k.cy_px,
            },
            "distortion": list(self.distortion),
            "colour_model": self.colour_model.to_dict() if self.colour_model else None,
            "object_width_m": self.object_width_m,
            "source": self.source,
            "extra": dict(self.extra),
        }

    @classmethod
    def from_dict(cls, data: dict) -> CameraCalibration:
        try:
            k = data["intrinsics"]
            intrinsics = PinholeIntrinsics(
                width_px=int(k["width_px"]),
                height_px=int(k["height_px"]),
                fx_px=float(k["fx_px"]),
                fy_px=float(k["fy_px"]),
                cx_px=float(k["cx_px"]),
                cy_px=float(k["cy_px"]),
            )
            colour = data.get("colour_model")
            return cls(
                intrinsics=intrinsics,
                distortion=tuple(float(d) for d in data.get("distortion", ())),
                colour_model=ColourModel.from_dict(colour) if colour else None,
                object_width_m=data.get("object_width_m"),
                source=str(data.get("source", "fov")),
                extra={str(a): float(b) for a, b in data.get("extra", {}).items()},
            )
        except KeyError as exc:
            raise CalibrationError(f"camera calibration lacks the field {exc.args[0]!r}") from exc
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"camera calibration is malformed: {exc}") from exc

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> CameraCalibration:
        try:
            data = json.loads(Path(path).read_text())
        except json.JSONDecodeError as exc:
            raise CalibrationError(f"{path}: not valid JSON ({exc})") from exc
        if not isinstance(data, dict):
            raise CalibrationError(f"{path}: expected a JSON object")
        return cls.from_dict(data)
