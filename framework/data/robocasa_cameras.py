"""Calibration of RoboCasa's two static views, in the PandaOmron's base frame (trace labels of GR00T data).

RoboCasa mounts ``robot0_agentview_left`` and ``robot0_agentview_right`` on the mobile base's body
``mobilebase0_support`` (the facts below are RoboCasa v0.2's ``CAM_CONFIGS["DEFAULT"]`` in
``robocasa/utils/camera_utils.py``, unchanged on robocasa main @be22d659; ``Kitchen._load_model`` in
``robocasa/environments/kitchen/kitchen.py`` writes ``pos``, ``quat`` (MuJoCo w, x, y, z) and ``fovy``
onto a ``<camera mode="fixed">`` inside that body). The cameras therefore move with the base and are
static in its frame. That frame is the frame of the GR00T RoboCasa state: robosuite's
``robot0_base_to_eef_pos`` (``state.end_effector_position_relative`` of ``meta/modality.json``,
``robocasa/utils/lerobot_utils.py``) is the grip site's position in the frame of the site
``mobilebase0_center``, which sits at the origin of ``mobilebase0_support`` with its orientation
(robosuite 1.5.2 ``models/assets/bases/omron_mobile_base.xml``). So the base frame plays the part of the
"world" of :mod:`framework.data.traces`, and the labels are the base-relative end-effector position
projected with the mount poses below.

**Image flip.** MuJoCo renders with row 0 at the bottom; RoboCasa flips the renders upright
(``img[::-1]``, ``robocasa/wrappers/gym_wrapper.py::get_basic_observation``, ``env_utils.py``), which is
the image the GR00T data stores and a policy sees. For the upright image the OpenCV camera axes are the
MuJoCo camera axes with y and z negated, and ``flip_vertical`` is false. Checked by rendering PandaOmron
with these cameras in robosuite (``tests/data/test_robocasa_cameras.py``).

**Not modelled.** RoboCasa's ``randomize_cameras`` (datasets named ``*_randcams``) jitters each episode's
mount (position sd 0.1 m, Euler angles sd 6 degrees) and records the result in the episode's
``ep_meta["cam_configs"]``; these labels use the nominal mounts (``docs/robocasa.md``, "Trace labels").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from framework.core.errors import DatasetError
from framework.data.traces import CameraCalibration, camera_short_name

# The base-relative end-effector position of the GR00T RoboCasa data (a modality.json slice of
# observation.state, written as its own column by `dcvla data merge`).
ROBOCASA_EEF_KEY = "state.end_effector_position_relative"
_MJ_TO_CV = np.diag([1.0, -1.0, -1.0])  # MuJoCo camera axes (x right, y up, -z forward) -> OpenCV axes


@dataclass(frozen=True)
class CameraMount:
    """A MuJoCo camera fixed on a body: pose in the body frame and vertical field of view."""

    pos: tuple[float, float, float]  # metres, in the parent body's frame
    quat_wxyz: tuple[float, float, float, float]  # MuJoCo order (w, x, y, z); need not be unit norm
    fovy_deg: float  # vertical field of view, degrees


# RoboCasa v0.2 robocasa/utils/camera_utils.py, CAM_CONFIGS["DEFAULT"] (parent_body "mobilebase0_support").
ROBOCASA_MOUNTS: dict[str, CameraMount] = {
    "robot0_agentview_left": CameraMount(
        (-0.5, 0.35, 1.05), (0.55623853, 0.29935253, -0.37678665, -0.6775092), 60.0
    ),
    "robot0_agentview_right": CameraMount(
        (-0.5, -0.35, 1.05),
        (0.6775091886520386, 0.3767866790294647, -0.2993525564670563, -0.55623859167099),
        60.0,
    ),
}
# Camera short names -> RoboCasa camera: GR00T's data names the views left_view / right_view
# (video.left_view = robot0_agentview_left), RoboCasa's own converter keeps the RoboCasa names.
ROBOCASA_CAMERA_NAMES: dict[str, str] = {
    "left_view": "robot0_agentview_left",
    "right_view": "robot0_agentview_right",
    "robot0_agentview_left": "robot0_agentview_left",
    "robot0_agentview_right": "robot0_agentview_right",
}


def quat_wxyz_to_matrix(quat: Sequence[float]) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion (w, x, y, z), normalized first (as MuJoCo does)."""
    w, x, y, z = np.asarray(quat, np.float64) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def mount_calibration(key: str, mount: CameraMount, height: int, width: int) -> CameraCalibration:
    """The OpenCV calibration of a mounted MuJoCo camera for its upright (flipped) ``height x width`` image.

    Args:
        key: Camera feature key (e.g. ``observation.images.left_view``).
        mount: Pose in the parent body's frame (that frame is the calibration's world) and fovy.
        height: Image height H (MuJoCo's fovy is vertical: ``fy = H / 2 / tan(fovy / 2)``).
        width: Image width W (square pixels: ``fx = fy``).

    Returns:
        A static camera; ``cx = (W - 1) / 2``, ``cy = (H - 1) / 2`` (pixel centres at integers).
    """
    f = 0.5 * height / np.tan(np.deg2rad(mount.fovy_deg) / 2)
    K = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    axes = quat_wxyz_to_matrix(mount.quat_wxyz) @ _MJ_TO_CV  # columns: OpenCV camera axes in the body frame
    extrinsics = np.eye(4)
    extrinsics[:3, :3] = axes.T
    extrinsics[:3, 3] = -axes.T @ np.asarray(mount.pos, np.float64)
    return CameraCalibration(key, K, int(width), int(height), True, extrinsics, None, False)


def robocasa_calibration(
    features: Mapping[str, dict], source: object, cameras: Sequence[str] | None = None
) -> dict[str, CameraCalibration]:
    """Calibrations of a RoboCasa dataset's static views, in the base frame, at the stored image size.

    Args:
        features: The dataset's ``meta/info.json`` features.
        source: The dataset's ``meta/info.json`` (named in errors).
        cameras: Camera keys to calibrate (None: every camera whose short name is in
            :data:`ROBOCASA_CAMERA_NAMES`).

    Returns:
        ``{camera_key: CameraCalibration}``.

    Raises:
        DatasetError: No static RoboCasa view among the cameras, a requested camera is not one, or its
            feature has no (H, W, 3) shape.
    """
    camera_keys = [k for k, f in features.items() if f.get("dtype") in ("video", "image")]
    selected = list(cameras) if cameras is not None else camera_keys
    out: dict[str, CameraCalibration] = {}
    for key in selected:
        name = ROBOCASA_CAMERA_NAMES.get(camera_short_name(key))
        if name is None:
            if cameras is not None:
                raise DatasetError(
                    source,
                    f"camera {key!r} is not a static RoboCasa view (short names: "
                    f"{', '.join(ROBOCASA_CAMERA_NAMES)})",
                )
            continue
        shape = features.get(key, {}).get("shape")
        if not isinstance(shape, list) or len(shape) != 3 or shape[2] != 3:
            raise DatasetError(source, f"feature {key!r}: shape {shape!r}, expected [height, width, 3]")
        out[key] = mount_calibration(key, ROBOCASA_MOUNTS[name], int(shape[0]), int(shape[1]))
    if not out:
        raise DatasetError(
            source,
            f"no static RoboCasa view among the cameras {camera_keys} (short names: "
            f"{', '.join(ROBOCASA_CAMERA_NAMES)})",
        )
    return out
