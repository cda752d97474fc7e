"""Trace labels: projection, calibration files, synthetic columns and ``add_traces`` on existing datasets."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

import framework.data.add_traces as add_traces_module
from framework.core.errors import DatasetError
from framework.core.method import ExtraFeature
from framework.data.add_traces import add_traces
from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.normalize import Normalizer
from framework.data.samples import TrainingSamples
from framework.data.synthetic.world import make_cameras
from framework.data.traces import (
    EEF_POS_KEY,
    future_indices,
    load_calibration,
    project_points,
    static_cameras,
    trace_key,
    trace_offsets,
    trace_valid_key,
)
from framework.data.writer import LeRobotV3Writer

STATIC = ["observation.images.front", "observation.images.side"]
TRACE_KEYS = [k for cam in STATIC for k in (trace_key(cam), trace_valid_key(cam))]
W, H = 40, 30


def _k(cx: float = (W - 1) / 2, cy: float = (H - 1) / 2, f: float = 50.0) -> np.ndarray:
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


# ------------------------------------------------------------------------------------------ projection


def test_optical_axis_lands_at_the_image_centre():
    uv, valid, depth = project_points(np.array([0.0, 0.0, 2.0]), _k(), np.eye(4), W, H)
    np.testing.assert_allclose(uv, [0.5, 0.5], atol=1e-7)
    assert valid and depth == pytest.approx(2.0)
    # "cx = W / 2" intrinsics put the axis half a pixel right of the centre under the OpenCV convention
    uv, _, _ = project_points(np.array([0.0, 0.0, 2.0]), _k(cx=W / 2, cy=H / 2), np.eye(4), W, H)
    np.testing.assert_allclose(uv, [0.5 + 0.5 / W, 0.5 + 0.5 / H], atol=1e-7)


def test_pixel_centres_edges_and_outside():
    K, z = _k(), 2.0
    # the point seen at pixel (row 3, column 7) -> centre of that pixel in normalized coordinates
    point = np.array([(7 - K[0, 2]) * z / K[0, 0], (3 - K[1, 2]) * z / K[1, 1], z])
    uv, valid, _ = project_points(point, K, np.eye(4), W, H)
    np.testing.assert_allclose(uv, [7.5 / W, 3.5 / H], atol=1e-6)
    assert valid
    left_edge = np.array([(-0.5 - K[0, 2]) * z / K[0, 0], 0.0, z])  # x = -0.5: u = 0, still inside
    outside = left_edge - [1e-3, 0.0, 0.0]
    far_right = np.array([5.0, 0.0, z])
    uv, valid, _ = project_points(np.stack([left_edge, outside, far_right]), K, np.eye(4), W, H)
    assert uv[0, 0] == pytest.approx(0.0, abs=1e-6) and valid.tolist() == [True, False, False]
    assert uv[1, 0] < 0 and uv[2, 0] > 1  # off-screen points keep their (unclipped) projection


def test_behind_camera_is_invalid_and_finite():
    points = np.array([[0.0, 0.0, -1.0], [0.3, -0.2, -0.5], [0.0, 0.0, 0.0], [0.1, 0.1, 1e-9]])
    uv, valid, depth = project_points(points, _k(), np.eye(4), W, H)
    assert not valid.any()
    assert np.isfinite(uv).all()
    np.testing.assert_allclose(depth, points[:, 2], atol=1e-7)


def test_flip_vertical_mirrors_v_like_a_flipped_image():
    rng = np.random.default_rng(0)
    points = np.stack([rng.uniform(-0.8, 0.8, 50), rng.uniform(-0.8, 0.8, 50), rng.uniform(0.5, 3, 50)], 1)
    uv, valid, depth = project_points(points, _k(), np.eye(4), W, H)
    uv_f, valid_f, depth_f = project_points(points, _k(), np.eye(4), W, H, flip_vertical=True)
    np.testing.assert_allclose(uv_f[:, 0], uv[:, 0])
    np.testing.assert_allclose(uv_f[:, 1], 1.0 - uv[:, 1], atol=1e-6)
    np.testing.assert_array_equal(valid_f, valid)
    np.testing.assert_array_equal(depth_f, depth)
    assert 0 < valid.sum() < len(valid)


def test_matches_the_tabletop_cameras_and_keeps_batch_shape():
    rng = np.random.default_rng(1)
    points = rng.uniform([-0.3, -0.3, 0.0], [0.3, 0.3, 0.5], size=(2, 6, 3))
    for key in STATIC:
        cam = make_cameras(64)[key]
        uv, valid, depth = project_points(points, cam.intrinsics, cam.extrinsics, 64, 64)
        assert uv.shape == (2, 6, 2) and valid.shape == depth.shape == (2, 6) and uv.dtype == np.float32
        pixels, z = cam.project(points.reshape(-1, 3))
        np.testing.assert_allclose(uv.reshape(-1, 2), (pixels + 0.5) / 64, atol=1e-6)
        np.testing.assert_allclose(depth.reshape(-1), z, rtol=1e-6)


def test_names_offsets_and_past_the_end_indices():
    assert trace_key("observation.images.front") == "observation.trace.front"
    assert trace_valid_key("observation.images.side") == "observation.trace_valid.side"
    assert trace_offsets() == [5, 10, 15, 20, 25]
    assert trace_offsets(3, 2) == [2, 4, 6]
    assert future_indices(0, 100).tolist() == [5, 10, 15, 20, 25]
    assert future_indices(12, 20).tolist() == [17, 19, 19, 19, 19]
    cams = {k: c.to_json() for k, c in make_cameras(32).items()}
    assert static_cameras(cams) == STATIC


# -------------------------------------------------------------------------------------- calibration


def _calibration(tmp_path: Path, mutate=None, name: str = "calib.yaml") -> Path:
    cams = {k: c.to_json() for k, c in make_cameras(32).items()}
    if mutate is not None:
        mutate(cams["observation.images.side"])
    path = tmp_path / name
    path.write_text(yaml.safe_dump(cams) if name.endswith(".yaml") else json.dumps(cams))
    return path


def _set(field, value):
    return lambda entry: entry.__setitem__(field, value)


@pytest.mark.parametrize(
    ("mutate", "field", "match"),
    [
        (lambda e: e.pop("intrinsics"), "intrinsics", "missing"),
        (_set("intrinsics", np.eye(3, 4).tolist()), "intrinsics", "3x3 matrix, got 3x4"),
        (_set("intrinsics", [[0, 0, 16], [0, 30, 16], [0, 0, 1]]), "intrinsics", "singular"),
        (_set("intrinsics", [[30, 0, 16], [0, 30, 16], [0, 1, 1]]), "intrinsics", r"\[0, 0, 1\]"),
        (_set("extrinsics_world_to_camera", np.eye(4)[:3].tolist()), "extrinsics_world_to_camera", "3x4"),
        (
            _set("extrinsics_world_to_camera", (2 * np.eye(4)).tolist()),
            "extrinsics_world_to_camera",
            "last row",
        ),
        (
            _set("extrinsics_world_to_camera", np.diag([2, 1, 1, 1.0]).tolist()),
            "extrinsics_world_to_camera",
            "rotation",
        ),
        (_set("extrinsics_world_to_camera", [[1, 0, 0, "a"]] * 4), "extrinsics_world_to_camera", "numeric"),
        (lambda e: e.pop("width"), "width", "positive integer"),
        (_set("height", 0), "height", "positive integer"),
        (_set("convention", "opengl"), "convention", "opencv"),
        (_set("flip_vertical", "yes"), "flip_vertical", "true or false"),
    ],
)
def test_bad_calibration_names_file_camera_and_field(tmp_path, mutate, field, match):
    path = _calibration(tmp_path, mutate)
    with pytest.raises(DatasetError, match=match) as info:
        load_calibration(path)
    assert str(path) in str(info.value) and f"'{field}'" in str(info.value)
    assert "observation.images.side" in str(info.value)


def test_calibration_files_yaml_json_and_malformed(tmp_path):
    yaml_cal = load_calibration(_calibration(tmp_path, _set("flip_vertical", True)))
    json_cal = load_calibration(_calibration(tmp_path, name="calib.json"))
    assert list(yaml_cal) == list(json_cal) and yaml_cal["observation.images.side"].flip_vertical
    assert (
        not yaml_cal["observation.images.wrist"].static
        and not json_cal["observation.images.front"].flip_vertical
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text("observation.images.front: [unclosed\n")
    with pytest.raises(DatasetError, match="malformed YAML") as info:
        load_calibration(bad)
    assert str(bad) in str(info.value)
    with pytest.raises(DatasetError, match="missing"):
        load_calibration(tmp_path / "absent.yaml")


# ------------------------------------------------------------------------------------ synthetic data


def test_synthetic_columns_are_the_projected_eef(synthetic_images):
    robot, demo = (LeRobotV3Dataset(p) for p in synthetic_images)
    cams = robot.read_meta_json("cameras.json")
    for key in TRACE_KEYS:
        assert robot.features[key]["dtype"] == "float32" and key in robot.stats
        assert key not in demo.features  # the demo embodiment needs no trace labels
    assert robot.features[trace_key(STATIC[0])]["shape"] == [2]
    invalid, partial = {cam: 0 for cam in STATIC}, 0
    for ep in range(robot.num_episodes):
        cols = robot.read_columns(ep, [EEF_POS_KEY, *TRACE_KEYS])
        for cam in STATIC:
            entry = cams[cam]
            uv, valid, _ = project_points(
                cols[EEF_POS_KEY],
                np.array(entry["intrinsics"]),
                np.array(entry["extrinsics_world_to_camera"]),
                entry["width"],
                entry["height"],
            )
            np.testing.assert_allclose(cols[trace_key(cam)], uv, atol=1e-6)
            np.testing.assert_array_equal(cols[trace_valid_key(cam)], valid.astype(np.float32))
            invalid[cam] += int((~valid).sum())
            partial += bool(0 < valid.mean() < 1)
    assert sum(invalid.values()) > 0 and partial >= 1, (invalid, partial)  # non-trivial validity


def test_loader_reads_future_targets_with_the_past_the_end_rule(synthetic_images):
    ds = LeRobotV3Dataset(synthetic_images[0])
    norm = Normalizer(ds.stats, {"observation.state": "identity", "action": "identity"})
    cam = STATIC[1]
    extra = [
        ExtraFeature(trace_key(cam), tuple(trace_offsets()), "trace"),
        ExtraFeature(trace_valid_key(cam), tuple(trace_offsets()), "valid"),
    ]
    samples = TrainingSamples(ds, [cam], "observation.state", "action", 4, norm, 0, episodes=[0], extra=extra)
    cols = ds.read_columns(0, [trace_key(cam), trace_valid_key(cam)])
    length = ds.episode(0).length
    for t in (0, length - 6, length - 1):
        s = samples[t]
        rows = future_indices(t, length)
        assert s["trace"].shape == (5, 2) and s["valid"].shape == (5,)
        np.testing.assert_array_equal(s["trace"].numpy(), cols[trace_key(cam)][rows])
        np.testing.assert_array_equal(s["valid"].numpy(), cols[trace_valid_key(cam)][rows])
        assert s["trace_is_pad"].tolist() == (t + np.array(trace_offsets()) >= length).tolist()


# ----------------------------------------------------------------------------------------- add_traces


@pytest.fixture(scope="module")
def stripped(synthetic_images, tmp_path_factory) -> Path:
    """The synthetic robot dataset rewritten without its trace columns (real-robot-like input)."""
    src = LeRobotV3Dataset(synthetic_images[0])
    root = tmp_path_factory.mktemp("stripped") / "robot"
    keep = {k: v for k, v in src.features.items() if k not in TRACE_KEYS}
    user = {
        k: v
        for k, v in keep.items()
        if k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")
    }
    with LeRobotV3Writer(root, src.fps, user, src.robot_type, use_videos=False) as writer:
        for ep in range(src.num_episodes):
            numeric = [k for k in user if k not in src.camera_keys]
            frames = dict(src.read_columns(ep, numeric))
            for cam in src.camera_keys:
                frames[cam] = src.read_frames(cam, ep, np.arange(src.episode(ep).length))
            writer.add_episode(frames, src.episode(ep).tasks[0])
        writer.write_meta_json("cameras.json", src.read_meta_json("cameras.json"))
    return root


def _copy(stripped: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "robot"
    shutil.copytree(stripped, dst)
    return dst


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in root.rglob("*")
        if p.is_file()
    }


def test_add_traces_reproduces_the_generator(stripped, synthetic_images, tmp_path):
    root = _copy(stripped, tmp_path)
    assert not any(k in LeRobotV3Dataset(root).features for k in TRACE_KEYS)
    calib = tmp_path / "calib.yaml"
    calib.write_text(yaml.safe_dump(json.loads((root / "meta/cameras.json").read_text())))
    tasks_inode = (root / "meta/tasks.parquet").stat().st_ino
    assert add_traces(root, calib) == TRACE_KEYS
    assert (root / "meta/tasks.parquet").stat().st_ino == tasks_inode  # unchanged files are hard-linked
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calib.yaml", "robot"]  # no leftovers
    got, ref = LeRobotV3Dataset(root), LeRobotV3Dataset(synthetic_images[0])
    for key in TRACE_KEYS:
        assert got.features[key] == ref.features[key]
        for stat, value in ref.stats[key].items():
            np.testing.assert_allclose(got.stats[key][stat], value, rtol=1e-12, err_msg=f"{key} {stat}")
    for ep in range(ref.num_episodes):
        a, b = (
            got.read_columns(ep, [*TRACE_KEYS, "observation.state"]),
            ref.read_columns(ep, [*TRACE_KEYS, "observation.state"]),
        )
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"episode {ep} {key}")
        for key in TRACE_KEYS:
            for stat, value in ref.episode_stats(ep)[key].items():
                np.testing.assert_allclose(got.episode_stats(ep)[key][stat], value, rtol=1e-12)
        np.testing.assert_array_equal(
            got.read_frames(STATIC[0], ep, [0, 3]), ref.read_frames(STATIC[0], ep, [0, 3])
        )
    hf = json.loads(pq.read_schema(got.data_file(0)).metadata[b"huggingface"])["info"]["features"]
    assert hf[trace_key(STATIC[0])]["length"] == 2 and hf[trace_valid_key(STATIC[0])]["_type"] == "Value"
    assert json.loads((root / "meta/cameras.json").read_text())[STATIC[0]]["flip_vertical"] is False


def test_add_traces_rerun_needs_overwrite_and_camera_choice(stripped, tmp_path):
    root = _copy(stripped, tmp_path)
    assert add_traces(root, cameras=[STATIC[1]]) == TRACE_KEYS[2:]  # calibration from meta/cameras.json
    before = _digest(root)
    with pytest.raises(DatasetError, match=r"already exist.*overwrite") as info:
        add_traces(root, cameras=[STATIC[1]])
    assert "info.json" in str(info.value) and _digest(root) == before
    assert add_traces(root, overwrite=True) == TRACE_KEYS
    ds = LeRobotV3Dataset(root)
    assert list(ds.features).count(trace_key(STATIC[1])) == 1
    assert pq.read_schema(ds.data_file(0)).names.count(trace_key(STATIC[1])) == 1
    with pytest.raises(DatasetError, match="not static"):
        add_traces(root, cameras=["observation.images.wrist"], overwrite=True)
    with pytest.raises(DatasetError, match=r"not in the calibration.*did you mean"):
        add_traces(root, cameras=["observation.images.frnt"], overwrite=True)


def test_add_traces_is_atomic(stripped, tmp_path, monkeypatch):
    root = _copy(stripped, tmp_path)
    before = _digest(root)

    def boom(*args, **kwargs):
        raise RuntimeError("injected failure")

    monkeypatch.setattr(add_traces_module, "_rewrite_episodes", boom)  # after the data files are written
    with pytest.raises(RuntimeError, match="injected"):
        add_traces(root)
    monkeypatch.undo()
    real_replace, calls = os.replace, []

    def second_rename_fails(src, dst):
        calls.append(src)
        if len(calls) == 2:
            raise OSError("injected rename failure")
        real_replace(src, dst)

    monkeypatch.setattr(add_traces_module.os, "replace", second_rename_fails)
    with pytest.raises(OSError, match="injected"):
        add_traces(root)
    monkeypatch.undo()
    assert len(calls) == 3  # old -> backup, new -> root (failed), backup -> root
    assert _digest(root) == before and sorted(p.name for p in tmp_path.iterdir()) == ["robot"]
    ds = LeRobotV3Dataset(root)
    assert (
        trace_key(STATIC[0]) not in ds.features
        and ds.read_columns(0, [EEF_POS_KEY])[EEF_POS_KEY].shape[1] == 3
    )


def _tiny(root: Path, eef: np.ndarray | None) -> Path:
    features = {"observation.state": {"dtype": "float32", "shape": [2], "names": None}}
    frames = {"observation.state": np.zeros((6, 2), np.float32)}
    if eef is not None:
        features[EEF_POS_KEY] = {"dtype": "float32", "shape": [3], "names": ["x", "y", "z"]}
        frames[EEF_POS_KEY] = eef
    features["observation.images.front"] = {"dtype": "image", "shape": [32, 32, 3], "names": None}
    frames["observation.images.front"] = np.zeros((6, 32, 32, 3), np.uint8)
    with LeRobotV3Writer(root, 10, features, "panda", use_videos=False) as writer:
        writer.add_episode(frames, "noop")
    return root


@pytest.mark.filterwarnings("ignore:invalid value encountered in cast")  # NaN stats by the writer
def test_add_traces_input_errors(tmp_path):
    calib = _calibration(tmp_path)
    root = _tiny(tmp_path / "no_eef", None)
    with pytest.raises(DatasetError, match=r"'observation\.eef_pos'.*float32\[3\]") as info:
        add_traces(root, calib)
    assert "info.json" in str(info.value)
    eef = np.zeros((6, 3), np.float32)
    eef[4, 1] = np.nan
    root = _tiny(tmp_path / "nan_eef", eef)
    with pytest.raises(
        DatasetError, match=r"episode 0: observation.eef_pos is not finite at frame\(s\) \[4\]"
    ):
        add_traces(root, calib, cameras=[STATIC[0]])
    with pytest.raises(DatasetError, match=r"'observation\.images\.side' is not a camera feature"):
        add_traces(root, calib)  # the calibration's side camera was not recorded
    with pytest.raises(DatasetError, match="no camera calibration"):
        add_traces(root)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calib.yaml", "nan_eef", "no_eef"]
