"""Camera calibrations of the tabletop scene in the OpenCV convention of the stored (upright) images.

A MuJoCo camera looks along its -z axis with +y up; robosuite's images are upside down (OpenGL rows) and
the env flips them. For the flipped image the OpenCV camera frame (x right, y down, z forward) is the
MuJoCo camera frame with y and z negated, and a point on the optical axis lands at pixel index
``(W - 1) / 2`` (``project_points`` uses ``u = (x + 0.5) / W``), so ``project_points(...,
flip_vertical=False)`` lands on the stored image.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from framework.data.traces import CameraCalibration

_MJ_TO_CV = np.diag([1.0, -1.0, -1.0])  # MuJoCo camera axes -> OpenCV camera axes


def intrinsics(fovy_deg: float, height: int, width: int) -> np.ndarray:
    """Pinhole K of a MuJoCo camera (square pixels, vertical field of view ``fovy_deg``)."""
    f = 0.5 * height / np.tan(np.deg2rad(fovy_deg) / 2)
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


def world_to_camera(sim: Any, camera: str) -> np.ndarray:
    """(4, 4) world-to-camera transform (OpenCV axes) of a camera at the current state."""
    cid = sim.model.camera_name2id(camera)
    rot = sim.data.cam_xmat[cid].reshape(3, 3) @ _MJ_TO_CV  # columns: OpenCV camera axes in world
    pos = sim.data.cam_xpos[cid]
    extrinsics = np.eye(4)
    extrinsics[:3, :3] = rot.T
    extrinsics[:3, 3] = -rot.T @ pos
    return extrinsics


def calibrations(
    sim: Any, cameras: Mapping[str, str], height: int, width: int
) -> dict[str, CameraCalibration]:
    """``{our name: CameraCalibration}`` for ``{our name: MuJoCo camera name}``.

    "wrist" cameras ride on the hand: ``static=False`` with no world extrinsics.
    """
    out = {}
    for name, camera in cameras.items():
        cid = sim.model.camera_name2id(camera)
        K = intrinsics(float(sim.model.cam_fovy[cid]), height, width)
        static = name != "wrist"
        out[name] = CameraCalibration(
            key=f"observation.images.{name}",
            intrinsics=K,
            width=width,
            height=height,
            static=static,
            extrinsics_world_to_camera=world_to_camera(sim, camera) if static else None,
            flip_vertical=False,
        )
    return out
