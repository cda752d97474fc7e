"""The writer: round trip through the reader and the same layout as lerobot's own files."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from data_helpers import fixture_root

from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.writer import DEFAULT_FEATURES, LeRobotV3Writer

PARQUETS = [
    "data/chunk-000/file-000.parquet",
    "meta/episodes/chunk-000/file-000.parquet",
    "meta/tasks.parquet",
]


def _rewrite_fixture(kind: str, out, vcodec: str = "libsvtav1") -> LeRobotV3Dataset:
    """Write the fixture's content again with our writer."""
    src = LeRobotV3Dataset(fixture_root(kind))
    features = {
        k: {kk: vv for kk, vv in f.items() if kk != "info"}
        for k, f in src.features.items()
        if k not in DEFAULT_FEATURES
    }
    with LeRobotV3Writer(
        out, src.fps, features, src.robot_type, use_videos=kind == "video", vcodec=vcodec
    ) as w:
        for ep in src.episodes:
            frames = src.read_columns(ep.index, ["observation.state", "action"])
            for key in src.camera_keys:
                frames[key] = src.read_frames(key, ep.index, np.arange(ep.length))
            w.add_episode(frames, ep.tasks[0])
    return src


@pytest.mark.parametrize("kind", ["video", "image"])
def test_layout_matches_lerobot(tmp_path, kind):
    out = tmp_path / "ours"
    src = _rewrite_fixture(kind, out)
    ours = LeRobotV3Dataset(out)
    # parquet schemas (column names, order and types) are the ones lerobot wrote
    for rel in PARQUETS:
        theirs_schema, ours_schema = pq.read_schema(src.root / rel), pq.read_schema(out / rel)
        assert ours_schema.remove_metadata().equals(theirs_schema.remove_metadata()), rel
        assert set((ours_schema.metadata or {}).keys()) == set((theirs_schema.metadata or {}).keys()), rel
    assert pq.ParquetFile(out / PARQUETS[0]).num_row_groups == 3  # one row group per episode
    # info.json is identical, including the video info blocks probed from our mp4 files
    assert json.loads((out / "meta/info.json").read_text()) == json.loads(
        (src.root / "meta/info.json").read_text()
    )
    theirs_stats = json.loads((src.root / "meta/stats.json").read_text())
    ours_stats = json.loads((out / "meta/stats.json").read_text())
    assert set(ours_stats) == set(theirs_stats)
    for key in theirs_stats:
        assert set(ours_stats[key]) == set(theirs_stats[key])
        for name in theirs_stats[key]:
            assert np.shape(ours_stats[key][name]) == np.shape(theirs_stats[key][name]), (key, name)
    np.testing.assert_allclose(ours_stats["action"]["mean"], theirs_stats["action"]["mean"], rtol=1e-5)
    # the content reads back the same
    assert ours.episodes == src.episodes
    assert ours.tasks == src.tasks
    for ep in range(3):
        a = src.read_columns(ep, ["observation.state", "action", "timestamp", "index", "task_index"])
        b = ours.read_columns(ep, list(a))
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
            assert a[key].dtype == b[key].dtype
        frames_a = src.read_frames("observation.images.wrist", ep, [0, 3])
        frames_b = ours.read_frames("observation.images.wrist", ep, [0, 3])
        if kind == "image":
            np.testing.assert_array_equal(frames_a, frames_b)
        else:
            assert np.abs(frames_a.astype(float) - frames_b).mean() < 4.0


def test_h264_and_episode_stats(tmp_path):
    out = tmp_path / "h264"
    _rewrite_fixture("video", out, vcodec="h264")
    ds = LeRobotV3Dataset(out)
    assert ds.features["observation.images.agentview"]["info"]["video.codec"] == "h264"
    frames = ds.read_frames("observation.images.agentview", 2, np.arange(7))
    assert frames.shape == (7, 64, 64, 3)
    stats = ds.episode_stats(1)
    assert stats["observation.state"]["count"].tolist() == [20]
    np.testing.assert_allclose(stats["observation.state"]["min"][0], 100.0)


def _features(size: int = 32) -> dict:
    return {
        "observation.images.cam": {"dtype": "video", "shape": [size, size, 3], "names": None},
        "observation.state": {"dtype": "float32", "shape": [2], "names": ["a", "b"]},
        "reward": {"dtype": "float32", "shape": [1], "names": None},
    }


def _episode(length: int, size: int = 32, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "observation.images.cam": rng.integers(0, 255, (length, size, size, 3), dtype=np.uint8),
        "observation.state": rng.normal(size=(length, 2)).astype(np.float32),
        "reward": rng.normal(size=length).astype(np.float32),
    }


def test_scalar_features_and_multiple_files(tmp_path):
    root = tmp_path / "ds"
    writer = LeRobotV3Writer(root, 10, _features(), "test", use_videos=False, data_files_size_in_mb=0)
    episodes = [_episode(5, seed=i) for i in range(3)]
    for i, ep in enumerate(episodes):
        writer.add_episode(ep, task=f"task {i % 2}")
    writer.write_meta_json("extra.json", {"hello": [1, 2]})
    writer.finalize()
    ds = LeRobotV3Dataset(root)
    assert [e.data_file_index for e in ds.episodes] == [0, 1, 2]  # a size limit of 0 MB: one file each
    assert ds.tasks == ["task 0", "task 1"]
    assert ds.read_meta_json("extra.json") == {"hello": [1, 2]}
    for i, ep in enumerate(episodes):
        cols = ds.read_columns(i, ["observation.state", "reward", "task_index"])
        np.testing.assert_array_equal(cols["observation.state"], ep["observation.state"])
        np.testing.assert_array_equal(cols["reward"], ep["reward"])
        np.testing.assert_array_equal(
            ds.read_frames("observation.images.cam", i, np.arange(5)), ep["observation.images.cam"]
        )
        assert cols["task_index"].tolist() == [i % 2] * 5


def test_exception_leaves_nothing(tmp_path):
    root = tmp_path / "ds"
    with pytest.raises(RuntimeError, match="boom"), LeRobotV3Writer(root, 10, _features(), "test") as writer:
        writer.add_episode(_episode(4), task="t")
        raise RuntimeError("boom")
    assert not root.exists()
    assert list(tmp_path.iterdir()) == []  # no temporary sibling left either


def test_bad_input_is_rejected(tmp_path):
    root = tmp_path / "ds"
    with pytest.raises(ValueError, match="even"):
        LeRobotV3Writer(root, 10, _features(size=15), "test")
    with pytest.raises(ValueError, match="narrower"):  # SVT-AV1 would kill the process (SIGFPE)
        LeRobotV3Writer(root, 10, _features(size=16), "test")
    LeRobotV3Writer(root, 10, _features(size=16), "test", vcodec="h264").abort()
    with LeRobotV3Writer(root, 10, _features(), "test", use_videos=False) as writer:
        bad = _episode(4)
        del bad["reward"]
        with pytest.raises(ValueError, match="missing \\['reward'\\]"):
            writer.add_episode(bad, task="never stored")
        bad = _episode(4)
        bad["observation.state"] = bad["observation.state"][:3]
        with pytest.raises(ValueError, match=r"observation\.state"):
            writer.add_episode(bad, task="t")
        writer.add_episode(_episode(4), task="t")
    assert LeRobotV3Dataset(root).num_episodes == 1
    assert LeRobotV3Dataset(root).tasks == ["t"]  # a rejected episode registers no task
    with pytest.raises(FileExistsError):
        LeRobotV3Writer(root, 10, _features(), "test")
    empty = LeRobotV3Writer(tmp_path / "empty", 10, _features(), "test")
    with pytest.raises(ValueError, match="no episodes"):
        empty.finalize()
    assert not (tmp_path / "empty").exists()
