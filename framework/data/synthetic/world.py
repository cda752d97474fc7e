"""A procedural tabletop world: pinhole cameras with real calibration and a fast numpy rasterizer.

World frame: metres, x away from the robot, y to the robot's left, z up; the table top is the plane z = 0
(x in [-0.35, 0.35], y in [-0.40, 0.40]). Cameras follow the OpenCV convention: camera x right, y down,
z forward; a pixel (row i, column j) has its centre at image coordinates (u, v) = (j, i), and a world
point X projects to ``(u, v, 1) ~ K @ (R @ X + t)`` with ``[R | t]`` the world-to-camera extrinsics.

Rendering draws, per camera: the table/floor/wall background (ray-plane intersection), the objects as
filled squares (blocks) and discs (buttons) sized by depth in painter's order (far first), the arm as a
thick segment and the gripper or hand on top. A 64x64 image takes well under a millisecond.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

COLORS: dict[str, tuple[int, int, int]] = {  # object colour names used in instructions -> RGB
    "red": (220, 40, 40),
    "green": (40, 180, 60),
    "blue": (50, 80, 220),
    "yellow": (230, 210, 40),
    "purple": (150, 60, 200),
    "orange": (240, 140, 30),
}
TABLE_HALF_EXTENT = (0.35, 0.40)  # table top half size along x and y, metres
_TABLE_RGB = np.array([150, 112, 74], np.float32)  # wood
_FLOOR_RGB = np.array([70, 70, 78], np.float32)
_WALL_RGB = np.array([185, 190, 200], np.float32)
_GROUND_PALETTE = np.stack([_FLOOR_RGB, _TABLE_RGB * 0.94, _TABLE_RGB]).astype(np.uint8)  # floor, table x2


@dataclass(frozen=True)
class SceneObject:
    """One object on the table."""

    name: str  # e.g. "red block"
    kind: str  # "block" (a cube) or "button" (a flat disc)
    color: str  # a key of COLORS
    size: float  # block edge / button diameter, metres
    height: float  # extent along z, metres


@dataclass(frozen=True)
class Embodiment:
    """How an embodiment's end effector and arm are drawn."""

    name: str  # robot_type written to the dataset
    palm_radius: float  # radius of the gripper body / hand, metres
    palm_rgb: tuple[int, int, int]  # colour of the gripper body / hand (drawn at the eef position)
    finger_rgb: tuple[int, int, int]  # colour of the fingers
    arm_rgb: tuple[int, int, int]  # colour of the arm segment
    arm_width: float  # arm thickness, metres
    shoulder: tuple[float, float, float]  # where the arm segment starts, world frame


def look_at(
    eye: np.ndarray, target: np.ndarray, up: tuple[float, float, float] = (0.0, 0.0, 1.0)
) -> np.ndarray:
    """World-to-camera extrinsics of a camera at ``eye`` looking at ``target`` (OpenCV axes).

    Args:
        eye: Camera centre (3,), world frame.
        target: A point on the optical axis (3,).
        up: World direction that should point up in the image (3,), not parallel to the view.

    Returns:
        float64 (4, 4) matrix ``[[R, t], [0, 1]]`` mapping world points to camera coordinates.
    """
    eye, target = np.asarray(eye, np.float64), np.asarray(target, np.float64)
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, np.float64))
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.stack([right, down, forward])
    extrinsics = np.eye(4)
    extrinsics[:3, :3] = rotation
    extrinsics[:3, 3] = -rotation @ eye
    return extrinsics


def pinhole(fov_deg: float, width: int, height: int) -> np.ndarray:
    """Intrinsics (3, 3) of a square-pixel camera with horizontal field of view ``fov_deg``."""
    focal = (width / 2) / np.tan(np.radians(fov_deg) / 2)
    return np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]])


@dataclass
class Camera:
    """A calibrated pinhole camera, static or attached to the end effector.

    A wrist camera's pose follows the end effector: its world-to-camera transform at a frame is
    ``eef_to_camera @ T(-eef_pos)``, the eef frame having its origin at the eef position and axes parallel
    to the world axes.
    """

    key: str  # feature key, e.g. "observation.images.front"
    intrinsics: np.ndarray  # (3, 3) K
    extrinsics: np.ndarray  # (4, 4) world->camera (static) or eef->camera (wrist)
    width: int  # pixels
    height: int  # pixels
    static: bool  # False: attached to the end effector

    def world_to_camera(self, eef_pos: np.ndarray | None = None) -> np.ndarray:
        """The (4, 4) world-to-camera transform (``eef_pos`` (3,) is needed for a wrist camera)."""
        if self.static:
            return self.extrinsics
        shift = np.eye(4)
        shift[:3, 3] = -np.asarray(eef_pos, np.float64)
        return self.extrinsics @ shift

    def project(self, points: np.ndarray, eef_pos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Project world points.

        Args:
            points: (N, 3) world coordinates.
            eef_pos: (3,) end-effector position (wrist cameras only).

        Returns:
            uv (N, 2) pixel coordinates (u = column, v = row) and depth (N,) along the optical axis.
        """
        pose = self.world_to_camera(eef_pos)
        cam = np.asarray(points, np.float64) @ pose[:3, :3].T + pose[:3, 3]
        depth = cam[:, 2]
        safe = np.where(np.abs(depth) < 1e-9, 1e-9, depth)
        uv = (cam[:, :2] / safe[:, None]) @ self.intrinsics[:2, :2].T + self.intrinsics[:2, 2]
        return uv, depth

    def to_json(self) -> dict:
        """The ``meta/cameras.json`` entry of this camera."""
        entry = {
            "intrinsics": self.intrinsics.tolist(),
            "extrinsics_world_to_camera": self.extrinsics.tolist() if self.static else None,
            "width": self.width,
            "height": self.height,
            "convention": "opencv",
            "static": self.static,
        }
        if not self.static:
            entry["extrinsics_eef_to_camera"] = self.extrinsics.tolist()
        return entry


def make_cameras(size: int) -> dict[str, Camera]:
    """The three cameras of the tabletop: two static views and a wrist view.

    Args:
        size: Square image size in pixels.

    Returns:
        ``{key: Camera}`` for ``observation.images.front``, ``.side`` and ``.wrist``.
    """
    front = look_at(np.array([0.5, 0.0, 0.6]), np.array([-0.08, 0.0, 0.0]))
    side = look_at(np.array([0.0, -0.55, 0.5]), np.array([-0.05, 0.0, 0.02]))
    # in the eef frame: 5 cm above the eef looking straight down, image up = world +x
    wrist = look_at(np.array([0.0, 0.0, 0.05]), np.array([0.0, 0.0, -1.0]), up=(1.0, 0.0, 0.0))
    return {
        "observation.images.front": Camera(
            "observation.images.front", pinhole(60, size, size), front, size, size, True
        ),
        "observation.images.side": Camera(
            "observation.images.side", pinhole(60, size, size), side, size, size, True
        ),
        "observation.images.wrist": Camera(
            "observation.images.wrist", pinhole(80, size, size), wrist, size, size, False
        ),
    }


class Renderer:
    """Draws the tabletop into one camera.

    Args:
        camera: The camera.
    """

    def __init__(self, camera: Camera) -> None:
        self.camera = camera
        h, w = camera.height, camera.width
        jj, ii = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pixels = np.stack([jj, ii, np.ones_like(jj)], axis=-1).reshape(-1, 3)
        rotation = camera.extrinsics[:3, :3]  # a wrist camera keeps its orientation (eef axes = world axes)
        self._rays = pixels @ np.linalg.inv(camera.intrinsics).T @ rotation  # world ray directions (H*W, 3)
        self._focal = float(camera.intrinsics[0, 0])
        self._slopes: np.ndarray | None = None
        self._static_background = self._background(None) if camera.static else None

    def _background(self, eef_pos: np.ndarray | None) -> np.ndarray:
        pose = self.camera.world_to_camera(eef_pos)
        cx, cy, cz = (-pose[:3, :3].T @ pose[:3, 3]).tolist()
        if self._slopes is None:  # per-pixel ray slopes, fixed because the orientation is fixed
            dz = self._rays[:, 2]
            self._hit = np.flatnonzero(dz < -1e-9)
            self._slopes = (self._rays[self._hit, :2] / dz[self._hit, None]).T.astype(np.float32).copy()
            self._sky = (_WALL_RGB - 25 * (dz[:, None] > 0.3)).astype(np.uint8)
        x = cx - cz * self._slopes[0]
        y = cy - cz * self._slopes[1]
        on_table = (np.abs(x) <= TABLE_HALF_EXTENT[0]) & (np.abs(y) <= TABLE_HALF_EXTENT[1])
        checker = (np.floor(x * 10) + np.floor(y * 10)).astype(np.int64) & 1
        ground = _GROUND_PALETTE[on_table * (1 + checker)]
        if len(self._hit) == len(self._sky):
            rgb = ground
        else:
            rgb = self._sky.copy()
            rgb[self._hit] = ground
        return rgb.reshape(self.camera.height, self.camera.width, 3)

    @staticmethod
    def _disc(img: np.ndarray, u: float, v: float, radius: float, rgb: tuple) -> None:
        h, w = img.shape[:2]
        r = max(radius, 0.6)
        j0, j1 = max(math.floor(u - r), 0), min(math.ceil(u + r) + 1, w)
        i0, i1 = max(math.floor(v - r), 0), min(math.ceil(v + r) + 1, h)
        if j0 >= j1 or i0 >= i1:
            return
        jj = np.arange(j0, j1)[None, :] - u
        ii = np.arange(i0, i1)[:, None] - v
        img[i0:i1, j0:j1][jj * jj + ii * ii <= r * r] = rgb

    @staticmethod
    def _square(img: np.ndarray, u: float, v: float, half: float, rgb: tuple) -> None:
        h, w = img.shape[:2]
        half = max(half, 0.5)
        j0, j1 = max(round(u - half), 0), min(round(u + half) + 1, w)
        i0, i1 = max(round(v - half), 0), min(round(v + half) + 1, h)
        if j0 < j1 and i0 < i1:
            img[i0:i1, j0:j1] = rgb

    @staticmethod
    def _segment(img: np.ndarray, a: tuple, b: tuple, width: float, rgb: tuple) -> None:
        h, w = img.shape[:2]
        r = max(width / 2, 0.5)
        j0, j1 = max(math.floor(min(a[0], b[0]) - r), 0), min(math.ceil(max(a[0], b[0]) + r) + 1, w)
        i0, i1 = max(math.floor(min(a[1], b[1]) - r), 0), min(math.ceil(max(a[1], b[1]) + r) + 1, h)
        if j0 >= j1 or i0 >= i1:
            return
        jj = np.arange(j0, j1, dtype=np.float64)[None, :] - a[0]
        ii = np.arange(i0, i1, dtype=np.float64)[:, None] - a[1]
        dx, dy = b[0] - a[0], b[1] - a[1]
        s = np.clip((jj * dx + ii * dy) / max(dx * dx + dy * dy, 1e-9), 0.0, 1.0)
        img[i0:i1, j0:j1][(jj - s * dx) ** 2 + (ii - s * dy) ** 2 <= r * r] = rgb

    def render(
        self,
        eef_pos: np.ndarray,
        opening: float,
        objects: list[SceneObject],
        positions: np.ndarray,
        body: Embodiment,
    ) -> np.ndarray:
        """Render one frame.

        Args:
            eef_pos: (3,) end-effector position, world frame.
            opening: Gripper/hand opening in [0, 1] (1: open).
            objects: The objects on the table.
            positions: (num_objects, 3) object centres, world frame.
            body: How to draw the embodiment.

        Returns:
            uint8 (H, W, 3) RGB image.
        """
        cam, focal = self.camera, self._focal
        img = self._static_background.copy() if cam.static else self._background(eef_pos)
        spread = (0.012 if body.name == "panda" else 0.02) + 0.03 * opening
        extra = np.array([body.shoulder, eef_pos, eef_pos, eef_pos])
        extra[2:, 1] += (spread, -spread)
        extra[2:, 2] -= 0.035
        uv, depth = cam.project(np.vstack([positions, extra]), eef_pos)
        uv, depth = uv.tolist(), depth.tolist()
        n = len(objects)
        for k in sorted(range(n), key=lambda k: -depth[k]):  # painter's order: far first
            if depth[k] <= 0.02:
                continue
            obj, (u, v), scale = objects[k], uv[k], focal / depth[k]
            rgb = COLORS[obj.color]
            if obj.kind == "block":
                self._square(img, u, v, obj.size / 2 * scale, tuple(int(c * 0.7) for c in rgb))
                self._square(img, u, v, obj.size / 2 * scale * 0.7, rgb)
            else:
                self._disc(img, u, v, obj.size / 2 * scale * 1.25, (60, 60, 60))
                self._disc(img, u, v, obj.size / 2 * scale, rgb)
        shoulder, eef, fingers = n, n + 1, (n + 2, n + 3)
        if cam.static and depth[shoulder] > 0.02 and depth[eef] > 0.02:
            arm_px = body.arm_width * focal * 2 / (depth[shoulder] + depth[eef])
            self._segment(img, uv[shoulder], uv[eef], arm_px, body.arm_rgb)
        # the gripper goes on top, the palm last so that it covers the eef pixel; the wrist camera sits
        # inside the hand and sees only the fingers
        parts = [*fingers, eef] if cam.static else list(fingers)
        for k in parts:
            if depth[k] <= 0.02:
                continue
            if k == eef:
                self._disc(img, *uv[eef], body.palm_radius * focal / depth[eef], body.palm_rgb)
            else:
                self._square(img, *uv[k], 0.008 * focal / depth[k], body.finger_rgb)
        return img
