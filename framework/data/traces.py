"""2-D end-effector trace labels: camera projection, calibration files and the dataset columns.

SeeTraceAct supervises, for every static camera, the end-effector position at ``t + n * Delta``
(n = 1..N, N = :data:`TRACE_POINTS` = 5, Delta = :data:`TRACE_STRIDE` = 5) in normalized image
coordinates, plus a validity flag (the point lies in front of the camera and inside the image).

**Projection** (:func:`project_points`). Calibration follows the OpenCV convention of ``meta/cameras.json``:
camera x right, y down, z forward; a world point X has camera coordinates ``c = R X + t`` (the 4x4
world-to-camera extrinsics ``[[R, t], [0, 1]]``), depth ``c_z`` and pixel coordinates
``(x, y) = (fx c_x / c_z + s c_y / c_z + cx, fy c_y / c_z + cy)``, where pixel (row i, column j) has its
centre at ``(x, y) = (j, i)``. The image therefore spans ``[-0.5, W - 0.5] x [-0.5, H - 0.5]`` and the
normalized coordinates are ``u = (x + 0.5) / W``, ``v = (y + 0.5) / H``: (0, 0) is the top-left corner of
the top-left pixel, (1, 1) the bottom-right corner of the bottom-right pixel, the centre of pixel (i, j)
is ``((j + 0.5) / W, (i + 0.5) / H)`` (the ``align_corners=False`` convention of image resizing, so labels
stay right for resized frames). A point on the optical axis of a camera with ``cx = (W - 1) / 2`` lands at
u = 0.5. Intrinsics whose ``cx = W / 2`` means "image centre" (MuJoCo/robosuite's
``get_camera_intrinsic_matrix``) use the other pixel convention: subtract 0.5 from ``cx`` and ``cy`` when
writing the calibration (otherwise labels are off by half a pixel, 0.5 / W).

**Vertical flip.** ``flip_vertical=True`` returns ``v' = 1 - v``: the label of the same point in the image
stored upside down (stored row r shows calibration row ``H - 1 - r``, e.g. OpenGL/MuJoCo render buffers
saved without flipping, or renders that an adapter flips before the policy sees them). Labels must follow
the images as they are stored and fed to the policy. ``u`` is never flipped.

**Validity** = ``depth > DEPTH_EPS`` and ``0 <= u <= 1`` and ``0 <= v <= 1`` (occlusion is not tested).
For points behind the camera the division uses ``DEPTH_EPS`` instead of the depth, so ``uv`` stays finite
(but meaningless, possibly very large); use the validity flag, never the raw value, for such points.

**Columns.** ``observation.eef_pos`` float32[3] (world frame, metres) and, per static camera with key
``...<short>`` (its last dotted component, e.g. ``observation.images.front`` -> ``front``),
``observation.trace.<short>`` float32[2] = (u, v) (not clipped: off-screen points keep their projection)
and ``observation.trace_valid.<short>`` float32[1] = 1.0 / 0.0 (float so that stats, normalization and
parquet stay as for every other numeric feature; a [1] feature is a scalar column and a sample gives it
as ``(K,)``). Frame t holds the projection of frame t: the future targets are read at offsets
:func:`trace_offsets` by the data layer (the method's ``ExtraFeature``).

**Past-the-end rule.** A target ``t + n * Delta`` beyond the episode's last frame takes the last frame's
values (trace and validity): the end effector is assumed to stay where the episode ended. These targets
are supervised like the others (no extra mask): the loader's ``<name>_is_pad`` flags them, and trace losses
ignore it by this rule (action losses still mask padded rows).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from framework.core.errors import DatasetError, InvalidInputError

EEF_POS_KEY = "observation.eef_pos"  # float32[3], world frame, metres
TRACE_PREFIX = "observation.trace."  # + camera short name: float32[2] (u, v)
TRACE_VALID_PREFIX = "observation.trace_valid."  # + camera short name: float32[1], 1.0 valid / 0.0 not
TRACE_POINTS = 5  # N: future points per sample
TRACE_STRIDE = 5  # Delta: frames between them
DEPTH_EPS = 1e-6  # metres: points at or behind this depth are invalid
_ROTATION_TOL = 1e-3  # tolerance of the orthonormality check of calibrated rotations


def camera_short_name(camera: str) -> str:
    """The last dotted component of a camera key (``"observation.images.front"`` -> ``"front"``)."""
    return camera.rsplit(".", 1)[-1]


def trace_key(camera: str) -> str:
    """Column of the projected trace (u, v) of a static camera: ``observation.trace.<short>``."""
    return TRACE_PREFIX + camera_short_name(camera)


def trace_valid_key(camera: str) -> str:
    """Column of the trace validity (1.0 / 0.0) of a static camera: ``observation.trace_valid.<short>``."""
    return TRACE_VALID_PREFIX + camera_short_name(camera)


def trace_offsets(n: int = TRACE_POINTS, stride: int = TRACE_STRIDE) -> list[int]:
    """Frame offsets of the trace targets: ``[stride, 2 * stride, ..., n * stride]`` ([5, ..., 25])."""
    return [stride * k for k in range(1, n + 1)]


def future_indices(t: int, length: int, n: int = TRACE_POINTS, stride: int = TRACE_STRIDE) -> np.ndarray:
    """Frames holding the targets of frame ``t`` under the past-the-end rule (clamped to ``length - 1``).

    Returns:
        int64 array (n,).
    """
    return np.minimum(t + np.asarray(trace_offsets(n, stride), np.int64), length - 1)


def project_points(
    points_world: np.ndarray,
    intrinsics: np.ndarray,
    extrinsics_world_to_camera: np.ndarray,
    width: int,
    height: int,
    flip_vertical: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project world points into a pinhole camera (OpenCV convention, see the module docstring).

    Args:
        points_world: (..., 3) world coordinates.
        intrinsics: (3, 3) K.
        extrinsics_world_to_camera: (4, 4) ``[[R, t], [0, 1]]``.
        width: Image width W in pixels (the one K refers to).
        height: Image height H in pixels.
        flip_vertical: Return ``v -> 1 - v`` (images stored upside down).

    Returns:
        uv float32 (..., 2) normalized (``u = (x + 0.5) / W``, ``v = (y + 0.5) / H``), finite for finite
        inputs; valid bool (...) = in front (depth > DEPTH_EPS) and ``0 <= u, v <= 1``; depth float32 (...)
        along the optical axis, metres.
    """
    points = np.asarray(points_world, np.float64)
    if points.shape[-1:] != (3,):
        raise ValueError(f"points_world must have shape (..., 3), got {points.shape}")
    K = np.asarray(intrinsics, np.float64)
    T = np.asarray(extrinsics_world_to_camera, np.float64)
    if K.shape != (3, 3) or T.shape != (4, 4):
        raise ValueError(f"intrinsics must be (3, 3) and extrinsics (4, 4), got {K.shape} and {T.shape}")
    cam = points @ T[:3, :3].T + T[:3, 3]
    depth = cam[..., 2]
    in_front = depth > DEPTH_EPS
    safe = np.where(in_front, depth, DEPTH_EPS)
    xy = (cam[..., :2] / safe[..., None]) @ K[:2, :2].T + K[:2, 2]
    uv = (xy + 0.5) / np.array([width, height], np.float64)
    if flip_vertical:
        uv[..., 1] = 1.0 - uv[..., 1]
    valid = in_front & np.all((uv >= 0.0) & (uv <= 1.0), axis=-1)
    return uv.astype(np.float32), valid, depth.astype(np.float32)


@dataclass(frozen=True)
class CameraCalibration:
    """One camera of a calibration file (the ``meta/cameras.json`` schema).

    Static cameras have ``extrinsics_world_to_camera``; a camera on the end effector has
    ``static=False``, no world extrinsics and optionally ``extrinsics_eef_to_camera`` (kept, not used for
    traces).
    """

    key: str  # camera feature key, e.g. "observation.images.front"
    intrinsics: np.ndarray  # (3, 3) K
    width: int  # pixels (of the image K refers to)
    height: int  # pixels
    static: bool  # fixed in the world (only static cameras get traces)
    extrinsics_world_to_camera: np.ndarray | None = None  # (4, 4), static cameras
    extrinsics_eef_to_camera: np.ndarray | None = None  # (4, 4), cameras on the end effector
    flip_vertical: bool = False  # images are stored upside down (see project_points)

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`project_points` with this camera: uv (..., 2), valid (...), depth (...)."""
        if not self.static or self.extrinsics_world_to_camera is None:
            raise ValueError(f"{self.key}: only static cameras with world extrinsics project world points")
        return project_points(
            points_world,
            self.intrinsics,
            self.extrinsics_world_to_camera,
            self.width,
            self.height,
            self.flip_vertical,
        )

    def to_json(self) -> dict[str, Any]:
        """The ``meta/cameras.json`` entry."""
        entry: dict[str, Any] = {
            "intrinsics": self.intrinsics.tolist(),
            "extrinsics_world_to_camera": (
                None if self.extrinsics_world_to_camera is None else self.extrinsics_world_to_camera.tolist()
            ),
            "width": self.width,
            "height": self.height,
            "convention": "opencv",
            "static": self.static,
            "flip_vertical": self.flip_vertical,
        }
        if self.extrinsics_eef_to_camera is not None:
            entry["extrinsics_eef_to_camera"] = self.extrinsics_eef_to_camera.tolist()
        return entry


def _matrix(source: object, key: str, entry: Mapping, name: str, shape: tuple[int, int]) -> np.ndarray:
    where = f"camera {key!r}, field {name!r}"
    if name not in entry or entry[name] is None:
        raise DatasetError(source, f"{where}: missing (expected a {shape[0]}x{shape[1]} matrix)")
    try:
        value = np.asarray(entry[name], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DatasetError(source, f"{where}: not a numeric matrix ({exc})") from exc
    if value.shape != shape:
        got = "x".join(map(str, value.shape)) or "a scalar"
        raise DatasetError(source, f"{where}: expected a {shape[0]}x{shape[1]} matrix, got {got}")
    if not np.isfinite(value).all():
        raise DatasetError(source, f"{where}: has non-finite values")
    return value


def _check_extrinsics(source: object, key: str, name: str, value: np.ndarray) -> None:
    where = f"camera {key!r}, field {name!r}"
    if not np.allclose(value[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise DatasetError(source, f"{where}: last row must be [0, 0, 0, 1], got {value[3].tolist()}")
    rotation = value[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=_ROTATION_TOL) or np.linalg.det(rotation) <= 0:
        raise DatasetError(source, f"{where}: the 3x3 block is not a rotation (orthonormal, det +1)")


def parse_camera(source: object, key: str, entry: object) -> CameraCalibration:
    """Validate one calibration entry.

    Args:
        source: The file it came from (named in errors).
        key: The camera key.
        entry: ``{"intrinsics", "extrinsics_world_to_camera", "width", "height", "static", ...}``.

    Returns:
        The camera.

    Raises:
        DatasetError: Naming ``source``, the camera and the field.
    """
    if not isinstance(entry, Mapping):
        raise DatasetError(
            source, f"camera {key!r}: expected a mapping of fields, got {type(entry).__name__}"
        )
    K = _matrix(source, key, entry, "intrinsics", (3, 3))
    if not np.allclose(K[2], [0.0, 0.0, 1.0], atol=1e-9) or K[1, 0] != 0.0:
        raise DatasetError(
            source, f"camera {key!r}, field 'intrinsics': expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"
        )
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise DatasetError(
            source, f"camera {key!r}, field 'intrinsics': fx and fy must be > 0 (K is singular or mirrored)"
        )
    size = {}
    for name in ("width", "height"):
        value = entry.get(name)
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise DatasetError(
                source, f"camera {key!r}, field {name!r}: expected a positive integer, got {value!r}"
            )
        size[name] = value
    convention = entry.get("convention", "opencv")
    if convention != "opencv":
        raise DatasetError(
            source,
            f"camera {key!r}, field 'convention': only 'opencv' (x right, y down, z forward) is supported, "
            f"got {convention!r}; convert the extrinsics",
        )
    world = entry.get("extrinsics_world_to_camera")
    static = entry.get("static", world is not None)
    flip = entry.get("flip_vertical", False)
    for name, value in (("static", static), ("flip_vertical", flip)):
        if not isinstance(value, bool):
            raise DatasetError(
                source, f"camera {key!r}, field {name!r}: expected true or false, got {value!r}"
            )
    extrinsics = None
    if static:
        extrinsics = _matrix(source, key, entry, "extrinsics_world_to_camera", (4, 4))
        _check_extrinsics(source, key, "extrinsics_world_to_camera", extrinsics)
    elif world is not None:
        raise DatasetError(
            source, f"camera {key!r}: 'static' is false but 'extrinsics_world_to_camera' is given"
        )
    eef = None
    if entry.get("extrinsics_eef_to_camera") is not None:
        eef = _matrix(source, key, entry, "extrinsics_eef_to_camera", (4, 4))
        _check_extrinsics(source, key, "extrinsics_eef_to_camera", eef)
    return CameraCalibration(key, K, size["width"], size["height"], static, extrinsics, eef, flip)


def parse_calibration(data: object, source: object) -> dict[str, CameraCalibration]:
    """Validate a whole calibration mapping ``{camera_key: entry}`` (see :func:`parse_camera`)."""
    if not isinstance(data, Mapping) or not data:
        raise DatasetError(source, "expected a non-empty mapping {camera_key: calibration}")
    return {str(key): parse_camera(source, str(key), entry) for key, entry in data.items()}


def load_calibration(path: Path) -> dict[str, CameraCalibration]:
    """Read a calibration file: YAML (``.yaml``/``.yml``) or JSON, in the ``meta/cameras.json`` schema.

    Per camera: ``intrinsics`` 3x3, ``width``, ``height`` (the image K refers to), ``static`` (default:
    whether world extrinsics are given), ``extrinsics_world_to_camera`` 4x4 (static cameras),
    optional ``extrinsics_eef_to_camera`` 4x4, ``convention`` (only ``"opencv"``), ``flip_vertical``
    (default false).

    Args:
        path: The file.

    Returns:
        ``{camera_key: CameraCalibration}`` in file order.

    Raises:
        DatasetError: The file is missing or malformed (naming the file, camera and field).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError as exc:
        raise DatasetError(path, "calibration file is missing") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(path, f"cannot read calibration file: {exc}") from exc
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise DatasetError(
            path, f"malformed {'JSON' if path.suffix.lower() == '.json' else 'YAML'}: {exc}"
        ) from exc
    return parse_calibration(data, path)


def static_cameras(calibration: Mapping[str, CameraCalibration | Mapping]) -> list[str]:
    """Keys of the static cameras, in calibration order (accepts parsed or raw ``cameras.json`` entries).

    Raises:
        InvalidInputError: Two static cameras share a short name (their trace columns would collide).
    """
    keys = [
        k
        for k, c in calibration.items()
        if (c.static if isinstance(c, CameraCalibration) else c.get("static"))
    ]
    check_short_names(keys)
    return keys


def check_short_names(cameras: Sequence[str]) -> None:
    """Raise InvalidInputError when two cameras map to the same trace columns."""
    seen: dict[str, str] = {}
    for cam in cameras:
        other = seen.setdefault(camera_short_name(cam), cam)
        if other != cam:
            raise InvalidInputError(f"cameras {other!r} and {cam!r} would both write {trace_key(cam)!r}")


def trace_features(cameras: Sequence[str]) -> dict[str, dict]:
    """``info.json`` feature specs of the trace columns of ``cameras`` (trace then validity per camera)."""
    check_short_names(cameras)
    out: dict[str, dict] = {}
    for cam in cameras:
        out[trace_key(cam)] = {"dtype": "float32", "shape": [2], "names": ["u", "v"]}
        out[trace_valid_key(cam)] = {"dtype": "float32", "shape": [1], "names": None}
    return out


def compute_traces(
    eef_pos: np.ndarray, calibration: Mapping[str, CameraCalibration], cameras: Sequence[str] | None = None
) -> dict[str, np.ndarray]:
    """The trace columns of one stretch of frames.

    Args:
        eef_pos: (T, 3) end-effector positions as stored (float32 ``observation.eef_pos``).
        calibration: Parsed cameras.
        cameras: Static cameras to project into (None: all static cameras of ``calibration``).

    Returns:
        ``{trace_key(cam): float32 (T, 2), trace_valid_key(cam): float32 (T,)}`` per camera.
    """
    cams = static_cameras(calibration) if cameras is None else list(cameras)
    check_short_names(cams)
    points = np.asarray(eef_pos, np.float32)  # the stored precision, so that both writers agree
    out: dict[str, np.ndarray] = {}
    for cam in cams:
        uv, valid, _ = calibration[cam].project(points)
        out[trace_key(cam)] = uv
        out[trace_valid_key(cam)] = valid.astype(np.float32)
    return out
