"""Malformed datasets raise DatasetError naming the file and the episode or key."""

from __future__ import annotations

import json
import re

import numpy as np
import pyarrow.parquet as pq
import pytest

from framework.core.errors import DatasetError, InvalidInputError
from framework.data.lerobot_v3 import LeRobotV3Dataset

DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"
VIDEO = "videos/observation.images.agentview/chunk-000/file-000.mp4"


def _edit_info(root, edit) -> None:
    path = root / "meta/info.json"
    info = json.loads(path.read_text())
    edit(info)
    path.write_text(json.dumps(info))


def _truncate(path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def test_malformed_info_json(fixture_copy):
    root = fixture_copy("image")
    (root / "meta/info.json").write_text('{"codebase_version": "v3.0", ')
    with pytest.raises(DatasetError, match="malformed JSON") as err:
        LeRobotV3Dataset(root)
    assert err.value.path.endswith("meta/info.json")
    assert isinstance(err.value, InvalidInputError) and err.value.exit_code == 2


def test_missing_key_and_wrong_version(fixture_copy):
    root = fixture_copy("image")
    _edit_info(root, lambda info: info.pop("fps"))
    with pytest.raises(DatasetError, match="missing key 'fps'") as err:
        LeRobotV3Dataset(root)
    assert "info.json" in str(err.value)
    _edit_info(root, lambda info: info.update(fps=20, codebase_version="v2.1"))
    with pytest.raises(DatasetError, match=re.escape("codebase_version is 'v2.1'; expected 'v3.0'")):
        LeRobotV3Dataset(root)
    _edit_info(root, lambda info: info.update(codebase_version="v3.0", total_frames=40))
    with pytest.raises(DatasetError, match="total_frames is 40"):
        LeRobotV3Dataset(root)


def test_bad_feature_declaration(fixture_copy):
    root = fixture_copy("image")
    _edit_info(root, lambda info: info["features"]["action"].pop("shape"))
    with pytest.raises(DatasetError, match=r"features\.action"):
        LeRobotV3Dataset(root)


def test_truncated_data_parquet(fixture_copy):
    root = fixture_copy("image")
    _truncate(root / DATA)
    with pytest.raises(DatasetError, match="truncated or corrupt") as err:
        LeRobotV3Dataset(root)
    assert err.value.path.endswith(DATA)
    lazy = LeRobotV3Dataset(root, validate=False)  # without validation, the first read reports it
    with pytest.raises(DatasetError, match="truncated or corrupt"):
        lazy.read_columns(0, ["action"])


def test_truncated_episodes_parquet(fixture_copy):
    root = fixture_copy("video")
    _truncate(root / EPISODES)
    with pytest.raises(DatasetError) as err:
        LeRobotV3Dataset(root)
    assert err.value.path.endswith(EPISODES)


def test_truncated_mp4(fixture_copy):
    root = fixture_copy("video")
    _truncate(root / VIDEO)
    ds = LeRobotV3Dataset(root)  # metadata and data files are fine
    with pytest.raises(DatasetError, match=re.escape("episode 1, observation.images.agentview")) as err:
        ds.read_frames("observation.images.agentview", 1, [0])
    assert err.value.path.endswith(VIDEO)
    ds.read_frames("observation.images.wrist", 1, [0])  # the other camera still decodes


def test_episode_length_mismatch(fixture_copy):
    root = fixture_copy("image")
    table = pq.read_table(root / DATA)
    keep = np.ones(table.num_rows, bool)
    keep[31] = False  # drop the last frame of episode 1
    pq.write_table(table.filter(keep), root / DATA)
    with pytest.raises(DatasetError, match="episode 1: meta/episodes gives 20 frames") as err:
        LeRobotV3Dataset(root)
    assert err.value.path.endswith(DATA)
    assert "19 rows" in err.value.message


def test_length_disagrees_with_index_range(fixture_copy):
    root = fixture_copy("image")
    table = pq.read_table(root / EPISODES)
    lengths = table.column("length").to_pylist()
    lengths[2] = 8
    table = table.set_column(table.column_names.index("length"), "length", [lengths])
    pq.write_table(table, root / EPISODES)
    with pytest.raises(DatasetError, match="episode 2: length 8") as err:
        LeRobotV3Dataset(root)
    assert err.value.path.endswith(EPISODES)


def test_missing_tasks_file(fixture_copy):
    root = fixture_copy("image")
    (root / "meta/tasks.parquet").unlink()
    with pytest.raises(DatasetError, match="missing") as err:
        LeRobotV3Dataset(root)
    assert err.value.path.endswith("tasks.parquet")
    with pytest.raises(DatasetError, match="does not exist"):
        LeRobotV3Dataset(root / "nope")
