"""``dataset_summary`` (printed by ``dcvla data info PATH``)."""

from __future__ import annotations

import json
import re

import numpy as np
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


# ------------------------------------------------------------------ GR00T v2: videos checked as for v3


def _v2(tmp_path, **kwargs):
    from test_gr00t_v2 import write_gr00t_dataset

    return write_gr00t_dataset(tmp_path / "v2", **kwargs)


def _wrist(root, episode: int):
    return root / f"videos/chunk-000/observation.images.wrist_view/episode_{episode:06d}.mp4"


@pytest.mark.parametrize("lead_frames", [0, 1])
def test_summary_of_gr00t_v2(tmp_path, lead_frames: int) -> None:
    """A sound v2 dataset passes, also with PickNPlace's extra leading frame (rows from 0.05 s)."""
    from test_gr00t_v2 import LENGTHS as V2_LENGTHS

    summary = dataset_summary(_v2(tmp_path, lead_frames=lead_frames))
    assert summary["codebase_version"] == "v2.1"
    assert summary["episode_lengths"] == list(V2_LENGTHS)


def test_gr00t_v2_video_with_fewer_frames_than_rows(tmp_path) -> None:
    """Episode 1: 12 rows (t = 0 .. 0.55 s at 20 fps); a 9-frame video ends at 0.4 s: rows 9-11 uncovered."""
    from framework.data.video import encode_video

    root = _v2(tmp_path)
    path = _wrist(root, 1)
    encode_video(path, np.zeros((9, 32, 32, 3), np.uint8), 20, codec="h264")
    with pytest.raises(DatasetError) as info:
        dataset_summary(root)
    message = str(info.value)
    assert message.startswith(f"{path}: episode 1, observation.images.wrist_view: ")
    assert "the video has 9 frames (0.000..0.400 s)" in message
    assert "episode_000001.parquet has 12 rows at 0.000..0.550 s; 3 row(s) have no frame" in message
    assert "first at 0.450 s" in message


def test_gr00t_v2_missing_video(tmp_path) -> None:
    root = _v2(tmp_path)
    path = _wrist(root, 0)
    path.unlink()
    with pytest.raises(DatasetError, match=rf"^{re.escape(str(path))}: episode 0, .*does not exist"):
        dataset_summary(root)


def test_gr00t_v2_truncated_video(tmp_path) -> None:
    """The first half of an mp4 (PyAV writes the index at the end): the file does not open."""
    root = _v2(tmp_path)
    path = _wrist(root, 1)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match=rf"^{re.escape(str(path))}: episode 1, .*(truncated|corrupt)"):
        dataset_summary(root)


def test_gr00t_v2_video_of_the_wrong_size(tmp_path) -> None:
    """Every frame present but 16x16 where info.json says 32x32: the decode check names the size."""
    from framework.data.video import encode_video

    root = _v2(tmp_path)
    path = _wrist(root, 0)
    encode_video(path, np.zeros((10, 16, 16, 3), np.uint8), 20, codec="h264")
    with pytest.raises(DatasetError, match=rf"^{re.escape(str(path))}: episode 0, .*\(16, 16\).*\(32, 32\)"):
        dataset_summary(root)
