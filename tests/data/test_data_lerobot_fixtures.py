"""Reading the two LeRobot v3.0 fixtures written by lerobot 0.4.4 (see shared/fixtures/README.md)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from data_helpers import LENGTHS, TASKS, expected_action, expected_frame, expected_state

from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.stats import QUANTILE_KEYS, STAT_KEYS, aggregate_stats, feature_stats, image_stats

CAMERAS = ["observation.images.agentview", "observation.images.wrist"]


def test_metadata(fixture_path, fixture_kind):
    ds = LeRobotV3Dataset(fixture_path)
    assert ds.codebase_version == "v3.0"
    assert ds.fps == 20
    assert ds.robot_type == "panda"
    assert ds.num_episodes == 3
    assert ds.num_frames == 39
    assert ds.tasks == list(TASKS)
    assert ds.camera_keys == CAMERAS
    assert ds.video_keys == (CAMERAS if fixture_kind == "video" else [])
    assert ds.features["observation.state"]["shape"] == [9]
    assert ds.features["observation.state"]["names"] == [f"state_{i}" for i in range(9)]
    assert ds.features["action"]["shape"] == [7]
    starts = [0, 12, 32]
    for ep, length in enumerate(LENGTHS):
        info = ds.episode(ep)
        assert info.index == ep
        assert info.length == length
        assert info.tasks == (TASKS[1] if ep == 1 else TASKS[0],)
        assert (info.dataset_from_index, info.dataset_to_index) == (starts[ep], starts[ep] + length)
        assert (info.data_chunk_index, info.data_file_index) == (0, 0)
    if fixture_kind == "video":
        segments = [ds.episode(e).videos[CAMERAS[0]] for e in range(3)]
        assert [s.from_timestamp for s in segments] == [0.0, 0.6, 1.6]
        assert [s.to_timestamp for s in segments] == [0.6, 1.6, 1.9500000000000002]


def test_state_action_exact(fixture_path):
    ds = LeRobotV3Dataset(fixture_path)
    for ep, length in enumerate(LENGTHS):
        cols = ds.read_columns(
            ep, ["observation.state", "action", "timestamp", "frame_index", "index", "task_index"]
        )
        assert cols["observation.state"].dtype == np.float32
        assert cols["observation.state"].shape == (length, 9)
        np.testing.assert_array_equal(
            cols["observation.state"], np.stack([expected_state(ep, f) for f in range(length)])
        )
        np.testing.assert_array_equal(
            cols["action"], np.stack([expected_action(ep, f) for f in range(length)])
        )
        np.testing.assert_array_equal(cols["timestamp"], (np.arange(length) / 20).astype(np.float32))
        np.testing.assert_array_equal(cols["frame_index"], np.arange(length))
        np.testing.assert_array_equal(cols["index"], np.arange(length) + [0, 12, 32][ep])
        assert set(cols["task_index"].tolist()) == {1 if ep == 1 else 0}
    # the README's example: ep 1, f 1 (g = 13)
    np.testing.assert_array_equal(
        ds.read_columns(1, ["observation.state"])["observation.state"][1],
        np.float32([101.0 + i / 10 for i in range(9)]),
    )


def _square_centroid(frame: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(frame.max(axis=-1) > 128)
    return np.array([xs.mean(), ys.mean()]) - 7.5


@pytest.mark.parametrize("key", CAMERAS)
def test_frames_match_rule(fixture_path, fixture_kind, key):
    ds = LeRobotV3Dataset(fixture_path)
    for ep, length in enumerate(LENGTHS):
        frames = ds.read_frames(key, ep, np.arange(length))
        assert frames.shape == (length, 64, 64, 3) and frames.dtype == np.uint8
        for f in range(length):
            want = expected_frame(key, ep, f)
            if fixture_kind == "image":  # PNG is lossless
                np.testing.assert_array_equal(frames[f], want)
                continue
            x, y = (2 * f, 24) if key.endswith("agentview") else (40, 2 * f)
            assert np.abs(_square_centroid(frames[f]) - [x, y]).max() <= 1.0, (ep, f)
            inner = frames[f][y + 3 : y + 13, x + 3 : x + 13].reshape(-1, 3).mean(axis=0)
            assert np.abs(inner - want[y + 8, x + 8]).max() <= 40, (ep, f, inner)
            assert np.abs(frames[f].astype(float) - want).mean() <= 2.5, (ep, f)


def test_random_access_frames(fixture_path):
    ds = LeRobotV3Dataset(fixture_path)
    key = CAMERAS[0]
    picks = [19, 0, 7, 7, 13]  # unordered, repeated
    frames = ds.read_frames(key, 1, picks)
    for frame, f in zip(frames, picks, strict=True):
        assert np.abs(_square_centroid(frame) - [2 * f, 24]).max() <= 1.0
    with pytest.raises(IndexError):
        ds.read_frames(key, 2, [7])


def test_stats_file(fixture_path):
    ds = LeRobotV3Dataset(fixture_path)
    stats = ds.stats
    assert set(stats) >= {"observation.state", "action", *CAMERAS, "timestamp", "index"}
    for key in CAMERAS:
        assert stats[key]["max"].shape == (3, 1, 1)
        np.testing.assert_array_equal(stats[key]["max"], np.ones((3, 1, 1)))
        assert stats[key]["count"].tolist() == [39]


def test_our_stats_reproduce_lerobot(fixture_path):
    """Our per-episode statistics and their aggregation reproduce lerobot's numbers.

    Differences: lerobot accumulates float32 features in float32 (its std drifts by ~1e-3 relative),
    and its image std is computed from overflowing uint8 squares, so image std is not compared.
    """
    ds = LeRobotV3Dataset(fixture_path)
    per_episode = []
    for ep in range(ds.num_episodes):
        cols = ds.read_columns(ep, ["observation.state", "action", "timestamp", "frame_index"])
        ours = {k: feature_stats(v) for k, v in cols.items()}
        ours["observation.images.agentview"] = image_stats(
            ds.read_frames("observation.images.agentview", ep, np.arange(LENGTHS[ep]))
        )
        theirs = ds.episode_stats(ep)
        for key, value in ours.items():
            for name in STAT_KEYS:
                if key.startswith("observation.images") and (
                    name == "std" or fixture_path.name.endswith("video")
                ):
                    continue  # decoded video pixels are lossy; image std differs (see docstring)
                rtol = 3e-3 if name == "std" else 1e-5
                np.testing.assert_allclose(
                    value[name], theirs[key][name], rtol=rtol, atol=1e-4, err_msg=f"{key} {name}"
                )
        per_episode.append(ours)
    aggregated = aggregate_stats(per_episode)
    reference = json.loads((fixture_path / "meta" / "stats.json").read_text())
    for key in ("observation.state", "action", "timestamp", "frame_index"):
        for name in STAT_KEYS:
            rtol = 3e-3 if name == "std" else 1e-5
            np.testing.assert_allclose(
                aggregated[key][name], reference[key][name], rtol=rtol, atol=1e-4, err_msg=f"{key} {name}"
            )
    # aggregated quantiles are the count-weighted means of the episode quantiles, as lerobot does
    q50 = sum(LENGTHS[e] * np.asarray(ds.episode_stats(e)["action"]["q50"]) for e in range(3)) / 39
    np.testing.assert_allclose(reference["action"]["q50"], q50, rtol=1e-9)
    assert set(QUANTILE_KEYS) <= set(aggregated["action"])


def test_image_rows_across_unaligned_row_groups(fixture_copy):
    """Images are read from the row groups holding an episode, wherever the group boundaries fall."""
    root = fixture_copy("image")
    path = root / "data/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    pq.write_table(table, path, row_group_size=5)
    assert pq.ParquetFile(path).num_row_groups == 8
    ds = LeRobotV3Dataset(root)
    for ep, length in enumerate(LENGTHS):
        frames = ds.read_frames(CAMERAS[1], ep, [length - 1, 0])
        np.testing.assert_array_equal(frames[0], expected_frame(CAMERAS[1], ep, length - 1))
        np.testing.assert_array_equal(frames[1], expected_frame(CAMERAS[1], ep, 0))
