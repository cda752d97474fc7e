"""The procedural synthetic dataset: a real LeRobot v3.0 dataset with calibration and paired demos."""

from __future__ import annotations

import json

import numpy as np
import pytest
from data_helpers import SMALL

from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.synthetic.config import SyntheticDataConfig
from framework.data.synthetic.dataset import GR1, PANDA, plan_episodes, write_synthetic_dataset
from framework.data.synthetic.world import make_cameras

CAMERAS = ["observation.images.front", "observation.images.side", "observation.images.wrist"]
STATIC = CAMERAS[:2]


def _project(entry: dict, points: np.ndarray) -> np.ndarray:
    K, T = np.array(entry["intrinsics"]), np.array(entry["extrinsics_world_to_camera"])
    cam = points @ T[:3, :3].T + T[:3, 3]
    assert (cam[:, 2] > 0).all()
    return cam[:, :2] / cam[:, 2:] @ K[:2, :2].T + K[:2, 2]


def test_features_tasks_and_lengths(synthetic_images):
    robot, demo = (LeRobotV3Dataset(p) for p in synthetic_images)
    assert robot.robot_type == "panda" and demo.robot_type == "gr1_humanoid"
    for ds in (robot, demo):
        assert ds.camera_keys == CAMERAS
        assert ds.features["observation.eef_pos"]["shape"] == [3]
        assert ds.fps == 20
        assert ds.num_episodes == SMALL["num_tasks"] * SMALL["episodes_per_task"]
        assert len(ds.tasks) == SMALL["num_tasks"]
        for ep in ds.episodes:
            assert len(ep.tasks) == 1
    assert robot.features["observation.state"]["shape"] == [8]
    assert robot.features["observation.state"]["names"][:3] == ["eef_pos_x", "eef_pos_y", "eef_pos_z"]
    assert robot.features["action"]["names"] == [
        "dpos_x",
        "dpos_y",
        "dpos_z",
        "drot_x",
        "drot_y",
        "drot_z",
        "gripper",
    ]
    assert demo.features["action"]["shape"] == [12]
    lengths = [e.length for e in robot.episodes]
    assert all(SMALL["min_length"] <= n <= SMALL["max_length"] for n in lengths)
    for ep in range(robot.num_episodes):  # state starts with the eef position; actions are bounded
        cols = robot.read_columns(ep, ["observation.state", "observation.eef_pos", "action"])
        np.testing.assert_array_equal(cols["observation.state"][:, :3], cols["observation.eef_pos"])
        assert np.abs(cols["action"]).max() <= 1.0
        assert set(np.unique(cols["action"][:, 6])) <= {-1.0, 1.0}


def test_calibration_file(synthetic_images):
    cams = json.loads((synthetic_images[0] / "meta" / "cameras.json").read_text())
    assert sorted(cams) == sorted(CAMERAS)
    for key, entry in cams.items():
        assert entry["convention"] == "opencv"
        assert (entry["width"], entry["height"]) == (SMALL["image_size"],) * 2
        K = np.array(entry["intrinsics"])
        assert K.shape == (3, 3) and K[2].tolist() == [0, 0, 1]
        extrinsics = (
            entry["extrinsics_world_to_camera"] if entry["static"] else entry["extrinsics_eef_to_camera"]
        )
        T = np.array(extrinsics)
        assert T.shape == (4, 4)
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
        assert entry["static"] == (key in STATIC)
    assert cams["observation.images.wrist"]["extrinsics_world_to_camera"] is None


def test_pairing_same_task_and_layout(synthetic_images):
    robot_root, demo_root = synthetic_images
    robot, demo = LeRobotV3Dataset(robot_root), LeRobotV3Dataset(demo_root)
    pairing = demo.read_meta_json("pairing.json")
    assert pairing["paired_with"] == robot_root.name
    assert sorted(r for _, r in pairing["pairs"]) == list(range(robot.num_episodes))
    robot_scene = robot.read_meta_json("scene.json")["episodes"]
    demo_scene = demo.read_meta_json("scene.json")["episodes"]
    for d, r in pairing["pairs"]:
        assert demo.episode(d).tasks == robot.episode(r).tasks
        assert demo_scene[d]["objects"] == robot_scene[r]["objects"]
        assert 1.25 <= demo.episode(d).length / robot.episode(r).length <= 1.55


def _check_gripper_pixels(root, body, exact: bool) -> int:
    """Project observation.eef_pos into the static views and look at the rendered pixel."""
    ds = LeRobotV3Dataset(root)
    cams = ds.read_meta_json("cameras.json")
    checked, hits = 0, 0
    for ep in range(ds.num_episodes):
        eef = ds.read_columns(ep, ["observation.eef_pos"])["observation.eef_pos"].astype(np.float64)
        for key in STATIC:
            uv = _project(cams[key], eef)
            size = cams[key]["width"]
            inside = np.flatnonzero(((uv >= 1) & (uv <= size - 2)).all(axis=1))
            frames = ds.read_frames(key, ep, inside)
            for f, (u, v) in zip(frames, uv[inside], strict=True):
                pixel = f[round(float(v)), round(float(u))].astype(int)
                checked += 1
                if exact:
                    hits += pixel.tolist() == list(body.palm_rgb)
                else:
                    hits += np.abs(pixel - body.palm_rgb).max() <= 60
    assert checked > 50
    assert hits >= (checked if exact else 0.9 * checked), (hits, checked)
    return checked


def test_projected_eef_lands_on_rendered_gripper(synthetic_images):
    robot_root, demo_root = synthetic_images
    _check_gripper_pixels(robot_root, PANDA, exact=True)
    _check_gripper_pixels(demo_root, GR1, exact=True)


def test_projected_eef_lands_on_gripper_in_video(synthetic_videos):
    _check_gripper_pixels(synthetic_videos[0], PANDA, exact=False)
    assert LeRobotV3Dataset(synthetic_videos[0]).video_keys == CAMERAS


def test_eef_leaves_static_views_in_some_episodes():
    robot, _ = plan_episodes(SyntheticDataConfig())
    cams = {k: c.to_json() for k, c in make_cameras(64).items()}
    for key in STATIC:
        outside = []
        for spec in robot:
            uv = _project(cams[key], spec.rollout()[0])
            outside.append(~((uv >= -0.5) & (uv <= 63.5)).all(axis=1))
        fraction = np.mean(np.concatenate(outside))
        partial = sum(o.any() and not o.all() for o in outside)
        assert 0.0 < fraction < 0.3, (key, fraction)
        assert partial >= 2, key


def test_deterministic_from_seed(tmp_path, synthetic_images):
    config = SyntheticDataConfig(**SMALL, use_videos=False)
    write_synthetic_dataset(tmp_path / "again", config)
    a, b = LeRobotV3Dataset(synthetic_images[0]), LeRobotV3Dataset(tmp_path / "again")
    assert a.tasks == b.tasks and a.episodes == b.episodes
    for ep in range(a.num_episodes):
        keys = ["observation.state", "action"]
        for key in keys:
            np.testing.assert_array_equal(a.read_columns(ep, keys)[key], b.read_columns(ep, keys)[key])
        np.testing.assert_array_equal(
            a.read_frames(CAMERAS[2], ep, [0, 5]), b.read_frames(CAMERAS[2], ep, [0, 5])
        )
    other, _ = plan_episodes(SyntheticDataConfig(**{**SMALL, "seed": 4}))
    assert not np.allclose(other[0].home, plan_episodes(config)[0][0].home)  # another seed, another dataset


def test_refuses_existing_root(synthetic_images):
    with pytest.raises(FileExistsError):
        write_synthetic_dataset(synthetic_images[0], SyntheticDataConfig(**SMALL, use_videos=False))


def test_narrow_images_fall_back_to_h264(tmp_path):
    config = SyntheticDataConfig(num_tasks=1, episodes_per_task=1, min_length=8, max_length=8, image_size=16)
    write_synthetic_dataset(tmp_path / "tiny", config)  # libsvtav1 would kill the process at this size
    ds = LeRobotV3Dataset(tmp_path / "tiny")
    assert ds.features["observation.images.front"]["info"]["video.codec"] == "h264"
    assert ds.read_frames("observation.images.wrist", 0, [7]).shape == (1, 16, 16, 3)
