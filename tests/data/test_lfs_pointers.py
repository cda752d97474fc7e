"""Git LFS pointer files in place of a dataset's parquet, mp4 or JSON files get an error that says so."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from test_gr00t_v2 import write_gr00t_dataset

from framework.core.errors import DatasetError
from framework.data.dataset import open_dataset
from framework.data.info import dataset_summary
from framework.data.video import VideoDecoder, probe_video

# A pointer as `git lfs pointer` writes it (git-lfs docs/spec.md): version line, oid, size.
POINTER = (
    "version https://git-lfs.github.com/spec/v1\n"
    "oid sha256:4d7a214614ab2935c943f9e0ff69d22eadbb8f32b1258daaa5e2ca24d17e2393\n"
    "size 48213\n"
)


def _point(path: Path) -> Path:
    """Replace ``path`` by a Git LFS pointer (as a clone without git-lfs leaves it)."""
    path.write_text(POINTER)
    return path


def _pointer_message(path: Path) -> str:
    """What the error must say: the file, that it is a pointer, the real size and the command to fetch it."""
    where = re.escape(str(path))
    return rf"{where}: (episode .*: )?this is a Git LFS pointer file.*48213 bytes.*git lfs pull"


@pytest.fixture
def v3_copy(tmp_path: Path, fixture_path: Path) -> Path:
    root = tmp_path / "v3"
    shutil.copytree(fixture_path, root)
    return root


@pytest.mark.parametrize(
    "relative",
    [
        "meta/info.json",
        "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
    ],
)
def test_v3_metadata_and_data_pointers(v3_copy: Path, relative: str) -> None:
    path = _point(v3_copy / relative)
    with pytest.raises(DatasetError, match=_pointer_message(path)):
        open_dataset(v3_copy)


def test_v3_video_pointer_is_reported_by_data_info(tmp_path: Path) -> None:
    from data_helpers import fixture_root

    root = tmp_path / "v3"
    shutil.copytree(fixture_root("video"), root)
    path = _point(root / "videos/observation.images.wrist/chunk-000/file-000.mp4")
    with pytest.raises(DatasetError, match=_pointer_message(path)):
        dataset_summary(root)


def test_decoder_and_probe_name_a_pointer(tmp_path: Path) -> None:
    path = _point(tmp_path / "episode_000000.mp4")
    with pytest.raises(DatasetError, match=_pointer_message(path)):
        VideoDecoder().decode(path, [0.0], tolerance_s=0.025)
    with pytest.raises(DatasetError, match=_pointer_message(path)):
        probe_video(path)


@pytest.mark.parametrize(
    "relative",
    [
        "meta/episodes.jsonl",
        "meta/modality.json",
        "data/chunk-000/episode_000001.parquet",
    ],
)
def test_gr00t_v2_pointers(tmp_path: Path, relative: str) -> None:
    root = write_gr00t_dataset(tmp_path / "v2")
    path = _point(root / relative)
    with pytest.raises(DatasetError, match=_pointer_message(path)):
        open_dataset(root)


def test_gr00t_v2_video_pointer(tmp_path: Path) -> None:
    root = write_gr00t_dataset(tmp_path / "v2")
    path = _point(root / "videos/chunk-000/observation.images.wrist_view/episode_000000.mp4")
    with pytest.raises(DatasetError, match=_pointer_message(path)):
        open_dataset(root).read_frames("observation.images.wrist_view", 0, [0])


def test_other_damage_is_not_called_a_pointer(tmp_path: Path) -> None:
    """A short text file that is no pointer, and a pointer of another spec line, keep the old messages."""
    root = write_gr00t_dataset(tmp_path / "v2")
    path = root / "data/chunk-000/episode_000000.parquet"
    path.write_text("version https://example.com/not-lfs\n")
    with pytest.raises(DatasetError, match=r"truncated or corrupt") as info:
        open_dataset(root)
    assert "LFS" not in str(info.value)
    video = tmp_path / "big.mp4"
    video.write_bytes(POINTER.encode() + b"x" * 2000)  # a pointer is under 1024 bytes
    with pytest.raises(DatasetError, match=r"cannot open video") as info:
        VideoDecoder().decode(video, [0.0], tolerance_s=0.025)
    assert "LFS" not in str(info.value)
