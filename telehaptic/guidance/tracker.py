"""Target tracking in the gripper camera image, every frame.

Two ways to segment the target:
- `ColourModel` (from calibration.colour_model_from_sample): an HSV box around the target's hue;
- `SalientSegmenter`: needs no colour; pixels whose colour stands out from the dominant background
  (estimated from the image border), the largest such blob being the target.

The tracker acquires the largest candidate blob, then keeps the candidate nearest its previous
position (so clutter of the same colour does not steal the track), and reports the image centre
(blob centroid), the width (bounding box), a confidence and loss. With the target's known width,
the pinhole model gives its distance: Z = f * W / w.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from telehaptic.drivers.camera import PinholeIntrinsics


def distance_from_width(width_px: float, object_width_m: float, focal_px: float) -> float:
    """Pinhole: an object of width W at depth Z spans w = f W / Z pixels, so Z = f W / w."""
    if width_px <= 0:
        raise ValueError(f"object width in the image must be positive, got {width_px} px")
    return focal_px * object_width_m / width_px


def width_from_distance(distance_m: float, object_width_m: float, focal_px: float) -> float:
    if distance_m <= 0:
        raise ValueError(f"distance must be positive, got {distance_m} m")
    return focal_px * object_width_m / distance_m


@dataclass(frozen=True)
class ColourModel:
    """HSV box in OpenCV units: hue 0..179 (wraps), saturation and value 0..255."""

    hue_centre: float
    hue_half_width: float
    saturation_min: int
    value_min: int

    def __post_init__(self) -> None:
        if not 0 <= self.hue_centre < 180:
            raise ValueError(f"hue centre must be in 0..179 (OpenCV hue), got {self.hue_centre}")
        if not 0 < self.hue_half_width <= 90:
            raise ValueError(f"hue half width must be in (0, 90], got {self.hue_half_width}")
        if not (0 <= self.saturation_min <= 255 and 0 <= self.value_min <= 255):
            raise ValueError(
                f"saturation/value minima must be in 0..255, got "
                f"{self.saturation_min}/{self.value_min}"
            )

    def mask(self, image_bgr: np.ndarray) -> np.ndarray:
        hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
        lo = self.hue_centre - self.hue_half_width
        hi = self.hue_centre + self.hue_half_width
        s, v = self.saturation_min, self.value_min
        ranges = []
        if lo < 0:
            ranges += [(0, hi), (180 + lo, 179)]
        elif hi > 179:
            ranges += [(lo, 179), (0, hi - 180)]
        else:
            ranges.append((lo, hi))
        mask = np.zeros(image_bgr.shape[:2], dtype=np.uint8)
        for h0, h1 in ranges:
            lower = np.array([math.ceil(h0), s, v], dtype=np.uint8)
            upper = np.array([math.floor(h1), 255, 255], dtype=np.uint8)
            mask |= cv2.inRange(hsv, lower, upper)
        return mask

    def to_dict(self) -> dict[str, float]:
        return {
            "hue_centre": self.hue_centre,
            "hue_half_width": self.hue_half_width,
            "saturation_min": self.saturation_min,
            "value_min": self.value_min,
        }

    @classmethod
    def from_dict(cls, data: dict[str, float]) -> ColourModel:
        return cls(
            hue_centre=float(data["hue_centre"]),
            hue_half_width=float(data["hue_half_width"]),
            saturation_min=int(data["saturation_min"]),
            value_min=int(data["value_min"]),
        )


@dataclass(frozen=True)
class SalientSegmenter:
    """Foreground = pixels far from the background colour in CIE Lab.

    The background colour is the median of the image border. Chroma (the L1 distance in a, b)
    separates coloured objects robustly under brightness changes; a larger lightness threshold
    catches grey/black/white objects on a coloured table. Frames wider than `work_width_px`
    are segmented at a reduced scale (the tracker refines the width at full resolution).
    """

    chroma_threshold: int = 16
    lightness_threshold: int = 60
    border_px: int = 4
    work_width_px: int = 320

    def mask(self, image_bgr: np.ndarray) -> np.ndarray:
        h, w = image_bgr.shape[:2]
        factor = max(1, w // self.work_width_px)
        small = (
            image_bgr
            if factor == 1
            else cv2.resize(image_bgr, (w // factor, h // factor), interpolation=cv2.INTER_AREA)
        )
        lab = cv2.cvtColor(small, cv2.COLOR_BGR2LAB)
        b = self.border_px
        border = np.concatenate(
            [
                lab[:b].reshape(-1, 3),
                lab[-b:].reshape(-1, 3),
                lab[:, :b].reshape(-1, 3),
                lab[:, -b:].reshape(-1, 3),
            ]
        )
        background = np.median(border, axis=0)
        diff = cv2.absdiff(lab, (*(float(v) for v in background), 0.0))
        dl, da, db = cv2.split(diff)
        salient = cv2.compare(cv2.add(da, db), self.chroma_threshold, cv2.CMP_GT)
        salient |= cv2.compare(dl, self.lightness_threshold, cv2.CMP_GT)
        if factor == 1:
            return salient
        full = cv2.resize(
            salient, (w // factor * factor, h // factor * factor), interpolation=cv2.INTER_NEAREST
        )
        if full.shape != (h, w):
            full = cv2.copyMakeBorder(
                full, 0, h - full.shape[0], 0, w - full.shape[1], cv2.BORDER_REPLICATE
            )
        return full


@dataclass(frozen=True)
class Observation:
    found: bool
    centre_px: tuple[float, float] = (math.nan, math.nan)
    width_px: float = math.nan
    height_px: float = math.nan
    area_px: int = 0
    bbox_px: tuple[int, int, int, int] = (0, 0, 0, 0)  # x, y, w, h
    confidence: float = 0.0
    distance_m: float | None = None
    # The blob touches the image's left or right edge: the width (and so the distance) is
    # only a lower (upper) bound.
    width_truncated: bool = False
    touches_border: bool = False

    @property
    def lost(self) -> bool:
        return not self.found


@dataclass
class TrackerConfig:
    object_width_m: float
    min_area_px: int = 12
    min_confidence: float = 0.35
    # During tracking, a candidate must be at least this fraction of the previous area.
    min_area_ratio: float = 0.25
    open_kernel_px: int = 3


@dataclass
class ObjectTracker:
    """Per-frame target tracker; `update(image)` returns an `Observation`."""

    intrinsics: PinholeIntrinsics
    config: TrackerConfig
    segmenter: ColourModel | SalientSegmenter = field(default_factory=SalientSegmenter)
    _previous: Observation | None = None
    frames_since_seen: int = 0

    def __post_init__(self) -> None:
        if self.config.object_width_m <= 0:
            raise ValueError(f"object width must be positive, got {self.config.object_width_m} m")
        k = self.config.open_kernel_px
        self._kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)) if k > 1 else None

    def reset(self) -> None:
        self._previous = None
        self.frames_since_seen = 0

    def update(self, image_bgr: np.ndarray) -> Observation:
        k = self.intrinsics
        if image_bgr.shape[:2] != (k.height_px, k.width_px):
            raise ValueError(
                f"frame is {image_bgr.shape[1]}x{image_bgr.shape[0]} but the tracker is "
                f"calibrated for {k.width_px}x{k.height_px}"
            )
        mask = self.segmenter.mask(image_bgr)
        if self._kernel is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._kernel)
        # Outer contours: much cheaper than labelling every pixel, and enough for blobs.
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        candidates = [b for b in map(_Blob.of, contours) if b.area_px >= self.config.min_area_px]
        blob = self._choose(candidates)
        if blob is None:
            return self._miss()
        x, y, w, h = blob.bbox
        left = x <= 0
        right = x + w >= k.width_px
        touches = left or right or y <= 0 or y + h >= k.height_px
        fill = min(1.0, blob.area_px / float(w * h))
        confidence = min(1.0, fill / 0.8) * (0.6 if touches else 1.0)
        if confidence < self.config.min_confidence:
            return self._miss()
        width = float(w) if left or right else _subpixel_width(image_bgr, blob)
        if not width > 0.0:
            # The sub-pixel edge search found no width (a blob with no measurable edges, e.g.
            # a thin sliver of noise): no size, so no distance -- not a target.
            return self._miss()
        distance = distance_from_width(width, self.config.object_width_m, k.focal_px)
        obs = Observation(
            found=True,
            centre_px=blob.centre,
            width_px=width,
            height_px=float(h),
            area_px=round(blob.area_px),
            bbox_px=(x, y, w, h),
            confidence=confidence,
            distance_m=distance,
            width_truncated=left or right,
            touches_border=touches,
        )
        self._previous = obs
        self.frames_since_seen = 0
        return obs

    def _choose(self, candidates: list[_Blob]) -> _Blob | None:
        if not candidates:
            return None
        prev = self._previous
        if prev is not None:
            big_enough = [
                b for b in candidates if b.area_px >= self.config.min_area_ratio * prev.area_px
            ]
            if big_enough:
                px, py = prev.centre_px
                return min(
                    big_enough, key=lambda b: (b.centre[0] - px) ** 2 + (b.centre[1] - py) ** 2
                )
        return max(candidates, key=lambda b: b.area_px)

    def _miss(self) -> Observation:
        self.frames_since_seen += 1
        self._previous = None  # re-acquire over the whole image
        return Observation(found=False)


@dataclass(frozen=True)
class _Blob:
    contour: np.ndarray
    bbox: tuple[int, int, int, int]
    area_px: float  # pixel count
    centre: tuple[float, float]

    @classmethod
    def of(cls, contour: np.ndarray) -> _Blob:
        x, y, w, h = cv2.boundingRect(contour)
        m = cv2.moments(contour)
        # The contour runs through the boundary pixels' centres: its polygon misses half a
        # pixel all round, so pixel count = polygon area + half the perimeter + 1 (exact for
        # filled rectangles).
        area = m["m00"] + 0.5 * cv2.arcLength(contour, True) + 1.0
        if m["m00"] > 0:
            centre = (m["m10"] / m["m00"], m["m01"] / m["m00"])
        else:
            centre = (x + (w - 1) / 2.0, y + (h - 1) / 2.0)
        return cls(contour, (x, y, w, h), area, centre)


_EDGE_BAND_PX = 2  # mask edges may be off by this much; coverage decides within it


def _subpixel_width(image_bgr: np.ndarray, blob: _Blob, max_rows: int = 24) -> float:
    """The blob's width with its edge pixels counted by how much of them the object covers.

    A thresholded mask counts a column as soon as the object covers enough of it, which makes
    widths about a pixel too large (3 % of the distance at 40 px). Edge pixels mix object and
    table colours linearly, so a pixel's coverage is its projection onto the line from the
    background colour (just outside the blob) to the object colour (inside). Per row (up to
    `max_rows`, spread over the middle half of the blob): full pixels strictly inside the mask's
    edge band, plus the coverage of the pixels within `_EDGE_BAND_PX` of each mask edge on
    either side; the median over rows.
    """
    x, y, w, h = blob.bbox
    band = _EDGE_BAND_PX
    c0, c1 = x - band - 1, x + w + band + 1
    if c0 < 0 or c1 > image_bgr.shape[1] or w < 2 * band + 3:
        return float(w)
    r0, r1 = y + h // 4, y + h - h // 4
    if r1 <= r0:
        r0, r1 = y, y + h
    rows = np.unique(np.linspace(r0, r1 - 1, min(max_rows, r1 - r0)).round().astype(int))
    roi = np.zeros((h, c1 - c0), np.uint8)
    cv2.drawContours(roi, [blob.contour], -1, 255, cv2.FILLED, offset=(-c0, -y))
    mask = roi[rows - y] > 0
    pixels = image_bgr[rows, c0:c1].astype(np.float32)
    if not mask.any(axis=1).all():
        return float(w)
    foreground = np.median(pixels[mask], axis=0)
    ring = np.concatenate([pixels[:, :band].reshape(-1, 3), pixels[:, -band:].reshape(-1, 3)])
    background = np.median(ring, axis=0)
    contrast = foreground - background
    denominator = float(contrast @ contrast)
    if denominator < 400.0:  # under 20 grey levels of contrast: coverage would be noise
        return float(w)
    coverage = np.clip(((pixels - background) @ contrast) / denominator, 0.0, 1.0)
    cols = mask.shape[1]
    first = mask.argmax(axis=1)
    last = cols - 1 - mask[:, ::-1].argmax(axis=1)
    index = np.arange(cols)[None, :]
    near_left = np.abs(index - first[:, None]) <= band
    near_right = np.abs(index - last[:, None]) <= band
    edge = near_left | near_right
    inside = (index > first[:, None] + band) & (index < last[:, None] - band)
    row_widths = inside.sum(axis=1) + np.where(edge, coverage, 0.0).sum(axis=1)
    return float(np.median(row_widths))


def draw_overlay(
    image_bgr: np.ndarray,
    observation: Observation,
    centre_px: tuple[float, float],
    centre_box_half_px: float,
    label: str | None = None,
) -> np.ndarray:
    """The operator view of seed figure 1: '+' sized as the object, '□' marking the centre area."""
    out = image_bgr.copy()
    cx, cy = centre_px
    half = max(2.0, centre_box_half_px)
    cv2.rectangle(
        out,
        (round(cx - half), round(cy - half)),
        (round(cx + half), round(cy + half)),
        (0, 255, 255),
        1,
        cv2.LINE_AA,
    )
    if observation.found:
        ox, oy = observation.centre_px
        arm = observation.width_px / 2.0
        colour = (0, 255, 0)
        cv2.line(
            out, (round(ox - arm), round(oy)), (round(ox + arm), round(oy)), colour, 1, cv2.LINE_AA
        )
        cv2.line(
            out, (round(ox), round(oy - arm)), (round(ox), round(oy + arm)), colour, 1, cv2.LINE_AA
        )
    if label:
        cv2.putText(
            out, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA
        )
    return out
