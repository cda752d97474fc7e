"""``dataset_summary`` (printed by ``dcvla data info PATH``)."""

from __future__ import annotations

import json

import pytest
from data_helpers import LENGTHS, TASKS

from framework.core.errors import DatasetError
from framework.data.info import dataset_summary


def test_summary_of_fixture(fixture_path, fixture_kind):
    summary = dataset_summary(fixture_path)
    json.dumps(summary)  # JSON-serializable as is
    assert summary["codebase_version"] == "v3.0"
    assert (summary["episodes"], summary["frames"], summary["fps"]) == (3, 39, 20)
    assert summary["robot_type"] == "panda"
    assert summary["tasks"] == list(TASKS)
    assert summary["episode_lengths"] == list(LENGTHS)
    assert summary["cameras"] == ["observation.images.agentview", "observation.images.wrist"]
    assert summary["features"]["observation.state"] == {
        "dtype": "float32",
        "shape": [9],
        "names": [f"state_{i}" for i in range(9)],
    }
    assert summary["features"]["observation.images.wrist"]["dtype"] == fixture_kind
    assert summary["has_calibration"] is False


def test_summary_of_synthetic(synthetic_images):
    summary = dataset_summary(synthetic_images[1])
    assert summary["has_calibration"] and summary["has_pairing"]
    assert summary["robot_type"] == "gr1_humanoid"


def test_summary_of_missing_dataset(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        dataset_summary(tmp_path / "nothing")
