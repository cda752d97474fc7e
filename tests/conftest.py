"""Fixtures shared by every test folder: a tiny synthetic dataset with paired demos."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from framework.data.synthetic import write_synthetic_dataset
from framework.data.synthetic.config import SyntheticDataConfig


@pytest.fixture(scope="session")
def tiny_datasets(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 2-task robot dataset (PNG images, 32x32) and its paired demo dataset."""
    root = tmp_path_factory.mktemp("data")
    config = SyntheticDataConfig(
        num_tasks=2, episodes_per_task=2, min_length=16, max_length=20, image_size=32, use_videos=False
    )
    write_synthetic_dataset(root / "robot", config, demo_root=root / "demo")
    return root / "robot", root / "demo"


@pytest.fixture(autouse=True, scope="session")
def _private_demo_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Keep the demo-feature and render-mesh caches of every test out of the user's ~/.cache."""
    os.environ["DCVLA_CACHE_DIR"] = str(tmp_path_factory.mktemp("demo_cache"))
    os.environ["DCVLA_MESH_CACHE_DIR"] = str(tmp_path_factory.mktemp("mesh_cache"))


@pytest.fixture
def offline_wandb(tmp_path, monkeypatch) -> Path:
    """W&B kept off the network and out of the home directory: offline, every folder under tmp_path."""
    home = tmp_path / "home"
    home.mkdir()
    for name in ("WANDB_API_KEY", "WANDB_BASE_URL", "WANDB_PROJECT", "WANDB_ENTITY", "WANDB_RUN_ID"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("NETRC", str(home / ".netrc"))
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    for name in ("WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR", "WANDB_ARTIFACT_DIR"):
        monkeypatch.setenv(name, str(home / name.lower()))
    return home
