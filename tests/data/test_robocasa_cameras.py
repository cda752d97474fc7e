"""RoboCasa's static views: the calibration from the mount facts, checked against robosuite renders.

The render check builds robosuite's PandaOmron (``Lift``, robosuite 1.5.2), adds RoboCasa's two agentview
cameras to ``mobilebase0_support`` as ``Kitchen._load_model`` does, and compares, for random arm, torso and
base poses, the projection of the base-relative grip site (computed as robosuite's ``base_to_eef_pos``)
with the rendered gripper in the upright (``[::-1]``) image. It is marked slow; run it with
``MUJOCO_GL=egl python -m pytest -m slow tests/data/test_robocasa_cameras.py``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from framework.core.errors import DatasetError
from framework.data.robocasa_cameras import (
    ROBOCASA_MOUNTS,
    CameraMount,
    mount_calibration,
    quat_wxyz_to_matrix,
    robocasa_calibration,
)

SIZE = 128  # RoboCasa's datasets render at 128 x 128


def test_quaternion_matches_scipy():
    for quat in [m.quat_wxyz for m in ROBOCASA_MOUNTS.values()] + [(0.3, -0.2, 0.9, 0.1)]:
        w, x, y, z = quat
        expected = Rotation.from_quat([x, y, z, w]).as_matrix()  # scipy: scalar last
        np.testing.assert_allclose(quat_wxyz_to_matrix(quat), expected, atol=1e-12)


def test_a_point_on_the_mujoco_viewing_axis_lands_at_the_image_centre():
    # identity mount: MuJoCo looks along -z with +y up. A point 1 m down -z is the centre; a point
    # above the axis (+y) is in the upper half of the upright image (v < 0.5), a point at +x is right.
    cal = mount_calibration("observation.images.left_view", CameraMount((0, 0, 0), (1, 0, 0, 0), 90.0), 4, 6)
    uv, valid, depth = cal.project(np.array([[0.0, 0.0, -1.0], [0.0, 0.2, -1.0], [0.2, 0.0, -1.0]]))
    np.testing.assert_allclose(uv[0], [0.5, 0.5], atol=1e-7)
    assert valid.all() and depth[0] == pytest.approx(1.0)
    assert uv[1][1] < 0.5 and uv[1][0] == pytest.approx(0.5)
    assert uv[2][0] > 0.5 and uv[2][1] == pytest.approx(0.5)
    # fovy 90 degrees, H = 4: f = 2 px; 0.2 m at 1 m is 0.4 px -> 0.1 of the height
    assert uv[1][1] == pytest.approx(0.5 - 0.4 / 4)
    # a mount at p sees its own position at depth 0 (invalid)
    cal = mount_calibration("k", CameraMount((1.0, 2.0, 3.0), (1, 0, 0, 0), 60.0), 4, 4)
    assert cal.project(np.array([1.0, 2.0, 3.0]))[2] == pytest.approx(0.0)


def test_calibration_follows_the_dataset_cameras_and_sizes():
    features = {
        "observation.images.left_view": {"dtype": "video", "shape": [256, 320, 3]},
        "observation.images.right_view": {"dtype": "video", "shape": [256, 320, 3]},
        "observation.images.wrist_view": {"dtype": "video", "shape": [256, 320, 3]},
        "observation.state": {"dtype": "float32", "shape": [16]},
    }
    cal = robocasa_calibration(features, "info.json")
    assert list(cal) == ["observation.images.left_view", "observation.images.right_view"]
    left = cal["observation.images.left_view"]
    assert (left.width, left.height) == (320, 256) and left.static and not left.flip_vertical
    assert left.intrinsics[1, 1] == pytest.approx(128 / np.tan(np.deg2rad(30)))
    assert left.intrinsics[0, 2] == pytest.approx(159.5) and left.intrinsics[1, 2] == pytest.approx(127.5)
    with pytest.raises(DatasetError, match=r"wrist_view.*not a static RoboCasa view"):
        robocasa_calibration(features, "info.json", ["observation.images.wrist_view"])
    with pytest.raises(DatasetError, match=r"info\.json.*no static RoboCasa view"):
        robocasa_calibration(
            {"observation.images.front": features["observation.images.left_view"]}, "info.json"
        )


@pytest.fixture(scope="module")
def panda_omron():
    """robosuite's PandaOmron with RoboCasa's agentview cameras."""
    pytest.importorskip("robosuite")
    from framework.benchmarks.gl import require_gl

    require_gl()
    import robosuite

    env = robosuite.make(
        "Lift",
        robots="PandaOmron",
        has_renderer=False,
        has_offscreen_renderer=True,
        use_camera_obs=False,
        ignore_done=True,
    )
    env.reset()
    root = ET.fromstring(env.model.get_xml())
    bodies = {b.get("name"): b for b in root.iter("body")}
    for name, mount in ROBOCASA_MOUNTS.items():  # as robocasa Kitchen._load_model writes them
        ET.SubElement(
            bodies["mobilebase0_support"],
            "camera",
            {
                "name": name,
                "mode": "fixed",
                "pos": " ".join(map(str, mount.pos)),
                "quat": " ".join(map(str, mount.quat_wxyz)),
                "fovy": str(mount.fovy_deg),
            },
        )
    env.reset_from_xml_string(ET.tostring(root, encoding="unicode"))
    yield env
    env.close()


def _segmentation(sim, camera: str, objtype: int) -> np.ndarray:
    """(H, W) ids of the objects of one type (5: geom, 6: site) seen by ``camera``, -1 elsewhere."""
    seg = sim.render(SIZE, SIZE, camera_name=camera, segmentation=True)[::-1]  # RoboCasa's upright flip
    return np.where(seg[..., 0] == objtype, seg[..., 1], -1)


@pytest.mark.slow  # building the robosuite scene: 9 s on an idle core, minutes on a loaded machine
def test_projected_grip_site_lands_on_the_rendered_gripper(panda_omron):
    """Over 8 random arm / torso / base poses, in both views (upright images, ``flip_vertical`` false).

    The projection is within 0.75 px of the rendered centre of the grip site's sphere (rendered alone;
    where the image border does not cut it) and within 3 px of the gripper's pixels (rendered alone: no
    occlusion by the arm; the grip site lies between the fingers, on the silhouette's edge when the
    gripper is seen side-on).
    """
    sim = panda_omron.sim
    model = sim.model
    gripper = [i for i in range(model.ngeom) if (model.geom_id2name(i) or "").startswith("gripper0_")]
    alpha = model.geom_rgba[:, 3].copy()
    center = model.site_name2id("mobilebase0_center")
    grip = model.site_name2id("gripper0_right_grip_site")  # robosuite draws it as a sphere
    model.site_rgba[:, 3] = 0.0
    model.site_rgba[grip, 3] = 1.0
    model.site_size[grip, 0] = 0.02  # radius 2 cm: a disc of about 2 px radius at 128 x 128

    def show(geoms: list[int]) -> None:  # every other geom invisible (and out of the segmentation)
        model.geom_rgba[:, 3] = 0.0
        model.geom_rgba[geoms, 3] = alpha[geoms]

    arm = panda_omron.robots[0]._ref_joint_pos_indexes
    base = [
        model.jnt_qposadr[model.joint_name2id(f"mobilebase0_joint_{j}")]
        for j in ("mobile_forward", "mobile_side", "mobile_yaw")
    ]
    torso = model.jnt_qposadr[model.joint_name2id("mobilebase0_joint_torso_height")]
    calibration = {
        name: mount_calibration(name, mount, SIZE, SIZE) for name, mount in ROBOCASA_MOUNTS.items()
    }
    rng = np.random.default_rng(0)
    q0 = sim.data.qpos.copy()
    checked = centred = 0
    for _ in range(8):
        q = q0.copy()
        q[arm] += rng.normal(0.0, 0.3, len(arm))
        q[base] = rng.uniform([-1.0, -1.0, -np.pi], [1.0, 1.0, np.pi])
        q[torso] = rng.uniform(0.0, 0.34)
        sim.data.qpos[:] = q
        sim.forward()
        rot = sim.data.site_xmat[center].reshape(3, 3)  # robosuite's base_to_eef_pos
        relative = rot.T @ (sim.data.site_xpos[grip] - sim.data.site_xpos[center])
        for camera, cal in calibration.items():
            uv, valid, _ = cal.project(relative)
            col, row = uv * SIZE - 0.5
            show([])
            rows, cols = np.nonzero(_segmentation(sim, camera, 6) == grip)
            assert valid and rows.size >= 3, (camera, rows.size)
            inside = min(rows.min(), cols.min()) > 0 and max(rows.max(), cols.max()) < SIZE - 1
            if inside:  # a disc cut by the image border has a shifted centre
                error = np.hypot(cols.mean() - col, rows.mean() - row)
                assert error < 0.75, (camera, col, row, cols.mean(), rows.mean())
                centred += 1
            show(gripper)
            rows, cols = np.nonzero(np.isin(_segmentation(sim, camera, 5), gripper))
            assert np.min(np.hypot(rows - row, cols - col)) <= 3.0, camera
            checked += 1
    assert checked == 16 and centred >= 12, (checked, centred)
