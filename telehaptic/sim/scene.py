"""The simulated workspace seen by the gripper camera: boxes on a table, rendered with a pinhole.

World frame: the table top is the plane z = 0, z points up, metres. A camera pose is the camera's
position in the world and the rotation matrix whose columns are the camera's x (image right),
y (image down) and z (optical axis) axes expressed in the world frame.

Rendering is a painter's algorithm over convex planar faces (table quad, box faces with back-face
culling), each clipped against the near plane and filled with OpenCV's sub-pixel polygon fill
(supersampled), then per-frame lighting noise (global gain jitter, a smooth illumination
gradient, pixel noise). Ground truth (where the target's top face projects) comes from the
same geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from telehaptic.drivers.camera import PinholeIntrinsics

NEAR_PLANE_M = 0.005
_SUBPIXEL_BITS = 4
_SUBPIXEL_SCALE = 1 << _SUBPIXEL_BITS


@dataclass(frozen=True)
class CameraPose:
    position_m: np.ndarray  # (3,) camera centre in the world
    rotation: np.ndarray  # (3, 3) world_from_camera: columns are camera x, y, z in the world

    def __post_init__(self) -> None:
        position = np.asarray(self.position_m, dtype=float).reshape(3)
        rotation = np.asarray(self.rotation, dtype=float).reshape(3, 3)
        if (
            float(np.abs(rotation.T @ rotation - np.eye(3)).max()) > 1e-6
            or np.linalg.det(rotation) < 0
        ):
            raise ValueError(
                "camera rotation must be a proper rotation matrix (orthonormal, det +1)"
            )
        object.__setattr__(self, "position_m", position)
        object.__setattr__(self, "rotation", rotation)

    @classmethod
    def looking_down(
        cls, x_m: float, y_m: float, height_m: float, yaw_rad: float = 0.0
    ) -> CameraPose:
        """Optical axis straight down; at yaw 0 image right is world +x and image down world -y."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        x_axis = np.array([c, s, 0.0])
        y_axis = np.array([s, -c, 0.0])
        z_axis = np.array([0.0, 0.0, -1.0])
        return cls(np.array([x_m, y_m, height_m]), np.column_stack([x_axis, y_axis, z_axis]))

    @classmethod
    def look_at(
        cls,
        eye_m: tuple[float, float, float],
        target_m: tuple[float, float, float],
        image_up_world: tuple[float, float, float] = (0.0, 1.0, 0.0),
    ) -> CameraPose:
        """Optical axis from `eye_m` through `target_m`; image up as close to the given world
        direction as the axis allows."""
        eye = np.asarray(eye_m, dtype=float)
        z_axis = np.asarray(target_m, dtype=float) - eye
        z_axis /= np.linalg.norm(z_axis)
        up = np.asarray(image_up_world, dtype=float)
        x_axis = np.cross(-up, z_axis)  # x = y cross z, with image y roughly -up
        if np.linalg.norm(x_axis) < 1e-9:
            raise ValueError("image-up direction is parallel to the optical axis")
        x_axis /= np.linalg.norm(x_axis)
        y_axis = np.cross(z_axis, x_axis)
        return cls(eye, np.column_stack([x_axis, y_axis, z_axis]))

    def to_camera(self, points_world_m: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N, 3) camera-frame points."""
        return (np.asarray(points_world_m, dtype=float) - self.position_m) @ self.rotation


@dataclass(frozen=True)
class Box:
    """An upright box standing on the table."""

    centre_xy_m: tuple[float, float]
    size_m: tuple[float, float, float]  # width (x), depth (y), height (z)
    colour_bgr: tuple[int, int, int]
    yaw_rad: float = 0.0

    def corners_m(self) -> np.ndarray:
        """(8, 3): the bottom four counter-clockwise seen from above, then the top four."""
        w, d, h = self.size_m
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        local = np.array([[-w / 2, -d / 2], [w / 2, -d / 2], [w / 2, d / 2], [-w / 2, d / 2]])
        xy = local @ np.array([[c, s], [-s, c]]) + np.asarray(self.centre_xy_m)
        bottom = np.column_stack([xy, np.zeros(4)])
        top = np.column_stack([xy, np.full(4, h)])
        return np.vstack([bottom, top])

    def faces(self) -> list[np.ndarray]:
        """Each face as (4, 3) corners, counter-clockwise seen from outside."""
        k = self.corners_m()
        faces = [k[[4, 5, 6, 7]]]  # top
        for i in range(4):
            j = (i + 1) % 4
            faces.append(k[[i, j, j + 4, i + 4]])
        return faces  # the bottom face is never visible (it stands on the table)

    @property
    def top_centre_m(self) -> np.ndarray:
        return np.array([self.centre_xy_m[0], self.centre_xy_m[1], self.size_m[2]])


@dataclass(frozen=True)
class Lighting:
    gain_jitter: float = 0.03  # std of the per-frame global brightness gain
    pixel_noise: float = 3.0  # std of additive per-pixel noise, grey levels
    gradient: float = 0.15  # peak-to-peak smooth illumination falloff across the image
    light_direction: tuple[float, float, float] = (0.35, 0.25, 1.0)  # towards the light
    ambient: float = 0.45


@dataclass(frozen=True)
class TruthView:
    """What the target's top face looks like from one camera pose (ground truth for tests)."""

    centre_px: tuple[float, float]
    width_px: float  # horizontal extent of the projected top face
    depth_m: float  # optical-axis depth of the top face centre
    in_view: bool  # the whole top face projects inside the image, in front of the camera


@dataclass
class Scene:
    intrinsics: PinholeIntrinsics
    target: Box
    clutter: list[Box] = field(default_factory=list)
    table_size_m: tuple[float, float] = (1.2, 0.8)
    table_colour_bgr: tuple[int, int, int] = (150, 165, 175)
    floor_colour_bgr: tuple[int, int, int] = (60, 60, 60)
    lighting: Lighting = field(default_factory=Lighting)
    seed: int = 0
    # Faces are filled aliased at this many times the resolution, then area-averaged down:
    # OpenCV's own anti-aliased fill grows polygons by about a pixel, which would bias widths.
    supersample: int = 2

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        if self.supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {self.supersample}")
        self._fine = self.intrinsics.scaled(
            self.intrinsics.width_px * self.supersample,
            self.intrinsics.height_px * self.supersample,
        )
        light = np.asarray(self.lighting.light_direction, dtype=float)
        self._light = light / np.linalg.norm(light)
        h, w = self.intrinsics.height_px, self.intrinsics.width_px
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        illumination = (1.0 - self.lighting.gradient * r2).astype(np.float32)
        self._illumination = cv2.merge([illumination] * 3)
        # Pixel noise drawn fresh every frame is the renderer's main cost; a small bank of
        # independent noise fields, picked at random per frame, looks the same to a tracker.
        self._noise_bank = self._rng.normal(0.0, self.lighting.pixel_noise, (4, h, w, 3)).astype(
            np.float32
        )

    # geometry ----------------------------------------------------------------------------
    def project(
        self, points_camera_m: np.ndarray, intrinsics: PinholeIntrinsics | None = None
    ) -> np.ndarray:
        k = intrinsics or self.intrinsics
        z = points_camera_m[:, 2]
        u = k.fx_px * points_camera_m[:, 0] / z + k.cx_px
        v = k.fy_px * points_camera_m[:, 1] / z + k.cy_px
        return np.column_stack([u, v])

    def truth(self, pose: CameraPose) -> TruthView:
        top = self.target.faces()[0]
        cam = pose.to_camera(top)
        centre_cam = pose.to_camera(self.target.top_centre_m[None, :])[0]
        if np.any(cam[:, 2] <= NEAR_PLANE_M):
            return TruthView((math.nan, math.nan), math.nan, float(centre_cam[2]), False)
        uv = self.project(cam)
        centre = self.project(centre_cam[None, :])[0]
        k = self.intrinsics
        inside = bool(
            np.all(uv[:, 0] >= 0)
            and np.all(uv[:, 0] <= k.width_px - 1)
            and np.all(uv[:, 1] >= 0)
            and np.all(uv[:, 1] <= k.height_px - 1)
        )
        return TruthView(
            centre_px=(float(centre[0]), float(centre[1])),
            width_px=float(uv[:, 0].max() - uv[:, 0].min()),
            depth_m=float(centre_cam[2]),
            in_view=inside,
        )

    # rendering ---------------------------------------------------------------------------
    def render(self, pose: CameraPose, noise: bool = True) -> np.ndarray:
        k = self._fine
        canvas = np.empty((k.height_px, k.width_px, 3), dtype=np.uint8)
        canvas[:] = self.floor_colour_bgr
        tw, td = self.table_size_m
        table = np.array(
            [
                [-tw / 2, -td / 2, 0.0],
                [tw / 2, -td / 2, 0.0],
                [tw / 2, td / 2, 0.0],
                [-tw / 2, td / 2, 0.0],
            ]
        )
        self._fill_face(
            canvas, pose, table, self._shade(self.table_colour_bgr, np.array([0, 0, 1.0]))
        )
        boxes = [self.target, *self.clutter]
        # Painter's order: farthest box first.
        order = sorted(
            range(len(boxes)),
            key=lambda i: -float(np.linalg.norm(boxes[i].top_centre_m - pose.position_m)),
        )
        for i in order:
            self._draw_box(canvas, pose, boxes[i])
        if self.supersample > 1:
            canvas = cv2.resize(
                canvas,
                (self.intrinsics.width_px, self.intrinsics.height_px),
                interpolation=cv2.INTER_AREA,
            )
        if not noise:
            return canvas
        gain = 1.0 + self.lighting.gain_jitter * self._rng.standard_normal()
        image = cv2.multiply(canvas, self._illumination, scale=gain, dtype=cv2.CV_32F)
        if self.lighting.pixel_noise > 0:
            cv2.add(image, self._noise_bank[self._rng.integers(len(self._noise_bank))], dst=image)
        out = np.empty(canvas.shape, dtype=np.uint8)
        cv2.convertScaleAbs(np.maximum(image, 0.0, out=image), dst=out)  # saturates at 255
        return out

    def _shade(self, colour_bgr: tuple[int, int, int], normal: np.ndarray) -> tuple[float, ...]:
        lambert = max(0.0, float(normal @ self._light))
        factor = self.lighting.ambient + (1.0 - self.lighting.ambient) * lambert
        return tuple(float(min(255.0, c * factor)) for c in colour_bgr)

    def _draw_box(self, canvas: np.ndarray, pose: CameraPose, box: Box) -> None:
        for face in box.faces():
            normal = np.cross(face[1] - face[0], face[2] - face[1])
            normal /= np.linalg.norm(normal)
            if normal @ (pose.position_m - face.mean(axis=0)) <= 0:
                continue  # back face
            self._fill_face(canvas, pose, face, self._shade(box.colour_bgr, normal))

    def _fill_face(
        self,
        canvas: np.ndarray,
        pose: CameraPose,
        face_world: np.ndarray,
        colour: tuple[float, ...],
    ) -> None:
        polygon = _clip_near(pose.to_camera(face_world))
        if len(polygon) < 3:
            return
        uv = _inset(self.project(polygon, self._fine), 0.5)
        # Keep the fixed-point coordinates well inside int32 for faces that graze the near plane.
        limit = 8.0 * max(self._fine.width_px, self._fine.height_px)
        uv = np.clip(uv, -limit, limit)
        points = np.round(uv * _SUBPIXEL_SCALE).astype(np.int32)
        cv2.fillPoly(canvas, [points], colour, lineType=cv2.LINE_8, shift=_SUBPIXEL_BITS)


def _inset(polygon_px: np.ndarray, distance_px: float) -> np.ndarray:
    """Move each edge of a convex polygon inwards by `distance_px`.

    OpenCV rounds vertices to whole pixels and fills the boundary pixels too, so a filled
    polygon is a pixel wider and taller than its outline; insetting by half a pixel makes the
    filled area match the geometric one (widths unbiased, which the distance estimate needs).
    """
    n = len(polygon_px)
    edges = np.roll(polygon_px, -1, axis=0) - polygon_px
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    if n < 3 or np.any(lengths < 1e-9):
        return polygon_px
    x, y = polygon_px[:, 0], polygon_px[:, 1]
    area2 = float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    if abs(area2) < 1e-9:
        return polygon_px
    sign = 1.0 if area2 > 0 else -1.0
    # Left normal (-ey, ex) points inside for a polygon with positive signed area.
    normals = sign * np.column_stack([-edges[:, 1], edges[:, 0]]) / lengths[:, None]
    out = np.empty_like(polygon_px)
    for i in range(n):
        n_prev, n_next = normals[i - 1], normals[i]
        bisector = n_prev + n_next
        cos_half = float(np.hypot(*bisector)) / 2.0
        if cos_half < 0.3:  # a very sharp corner: do not let its miter run away
            out[i] = polygon_px[i] + distance_px * n_next
            continue
        out[i] = polygon_px[i] + distance_px * bisector / (2.0 * cos_half * cos_half)
    return out


def _clip_near(polygon_camera_m: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex polygon against z >= NEAR_PLANE_M."""
    out: list[np.ndarray] = []
    n = len(polygon_camera_m)
    for i in range(n):
        a = polygon_camera_m[i]
        b = polygon_camera_m[(i + 1) % n]
        a_in = a[2] >= NEAR_PLANE_M
        b_in = b[2] >= NEAR_PLANE_M
        if a_in:
            out.append(a)
        if a_in != b_in:
            t = (NEAR_PLANE_M - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.empty((0, 3))


def render_chessboard(
    intrinsics: PinholeIntrinsics,
    pose: CameraPose,
    inner_corners: tuple[int, int] = (8, 6),
    square_m: float = 0.025,
    background_grey: int = 110,
) -> np.ndarray:
    """A flat chessboard lying on the table (its corner at the world origin), seen from `pose`.

    `inner_corners` is OpenCV's pattern size (columns, rows of inner corners); the board has one
    more square each way plus a white margin of one square, as printed boards do.
    """
    cols, rows = inner_corners[0] + 1, inner_corners[1] + 1
    texel_per_square = 40
    margin = texel_per_square
    tex_w = cols * texel_per_square + 2 * margin
    tex_h = rows * texel_per_square + 2 * margin
    texture = np.full((tex_h, tex_w), 255, dtype=np.uint8)
    for r in range(rows):
        for c in range(cols):
            if (r + c) % 2 == 0:
                y0, x0 = margin + r * texel_per_square, margin + c * texel_per_square
                texture[y0 : y0 + texel_per_square, x0 : x0 + texel_per_square] = 0
    metres_per_texel = square_m / texel_per_square
    # texel (tx, ty) -> world (x, y, 0); the board's first inner corner is at world (0, 0).
    # Texel centres are at integer coordinates, so a square's edge lies half a texel before
    # its first texel's centre.
    corner_texel = margin + texel_per_square - 0.5
    world_from_texel = np.array(
        [
            [metres_per_texel, 0.0, -corner_texel * metres_per_texel],
            [0.0, metres_per_texel, -corner_texel * metres_per_texel],
            [0.0, 0.0, 1.0],
        ]
    )
    r = pose.rotation.T
    t = -r @ pose.position_m
    image_from_world_plane = intrinsics.matrix() @ np.column_stack([r[:, 0], r[:, 1], t])
    homography = image_from_world_plane @ world_from_texel
    board = cv2.warpPerspective(
        texture,
        homography,
        (intrinsics.width_px, intrinsics.height_px),
        flags=cv2.INTER_AREA,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    mask = (
        cv2.warpPerspective(
            np.full_like(texture, 255),
            homography,
            (intrinsics.width_px, intrinsics.height_px),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        ).astype(np.float32)
        / 255.0
    )
    grey = board.astype(np.float32) * mask + background_grey * (1.0 - mask)
    return cv2.cvtColor(np.clip(grey, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
