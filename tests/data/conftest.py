from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from data_helpers import SMALL, fixture_root

from framework.data.synthetic import write_synthetic_dataset
from framework.data.synthetic.config import SyntheticDataConfig


@pytest.fixture(params=["video", "image"])
def fixture_kind(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture
def fixture_path(fixture_kind: str) -> Path:
    return fixture_root(fixture_kind)


@pytest.fixture
def fixture_copy(tmp_path: Path) -> callable:
    """Copy a fixture into tmp_path (for corruption tests)."""

    def make(kind: str) -> Path:
        dst = tmp_path / f"copy_{kind}"
        shutil.copytree(fixture_root(kind), dst)
        return dst

    return make


@pytest.fixture(scope="session")
def synthetic_images(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A small synthetic dataset with PNG images (exact pixels) and its paired demos."""
    base = tmp_path_factory.mktemp("synthetic_images")
    config = SyntheticDataConfig(**SMALL, use_videos=False)
    write_synthetic_dataset(base / "robot", config, base / "demo")
    return base / "robot", base / "demo"


@pytest.fixture(scope="session")
def synthetic_videos(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The same dataset with mp4 cameras (lerobot's default codec, libsvtav1)."""
    base = tmp_path_factory.mktemp("synthetic_videos")
    config = SyntheticDataConfig(**SMALL, use_videos=True)
    write_synthetic_dataset(base / "robot", config, base / "demo")
    return base / "robot", base / "demo"
