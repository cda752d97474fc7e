"""Demo feature cache: round trip, precision, invalidation (dataset / encoder key), collisions, atomicity."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
import torch

import framework.data.demo_cache as demo_cache
from framework.core.errors import DatasetError
from framework.data.demo_cache import DemoFeatureCache, default_cache_dir, feature_key

KEY_A = "a1" * 32
KEY_B = "b2" * 32


@pytest.fixture
def dataset(tmp_path: Path, tiny_datasets: tuple[Path, Path]) -> Path:
    """A private copy of the tiny demo dataset (timestamps preserved), safe to modify."""
    return Path(shutil.copytree(tiny_datasets[1], tmp_path / "demo"))


def _features(n: int = 24, c: int = 16, seed: int = 0) -> torch.Tensor:
    return torch.randn(n, c, generator=torch.Generator().manual_seed(seed)) * 3


def test_round_trip_layout_and_fp16_precision(tmp_path, dataset):
    cache = DemoFeatureCache(tmp_path / "cache")
    feats = _features()
    assert cache.load(dataset, 3, KEY_A) is None
    path = cache.save(dataset, 3, KEY_A, feats)
    fp = cache.dataset_fingerprint(dataset)
    assert len(fp) == 64
    assert path == tmp_path / "cache" / fp[:16] / KEY_A[:16] / "episode_000003.safetensors"
    assert path == cache.path(dataset, 3, KEY_A)
    loaded = cache.load(dataset, 3, KEY_A)
    assert loaded.dtype == torch.float32 and loaded.shape == feats.shape
    torch.testing.assert_close(loaded, feats.half().float(), atol=0, rtol=0)
    assert path.stat().st_size < feats.numel() * 4  # stored as float16


def test_values_beyond_fp16_are_kept_in_fp32(tmp_path, dataset):
    cache = DemoFeatureCache(tmp_path / "cache")
    feats = _features()
    feats[0, 0] = 1e6
    cache.save(dataset, 0, KEY_A, feats)
    torch.testing.assert_close(cache.load(dataset, 0, KEY_A), feats, atol=0, rtol=0)
    with pytest.raises(ValueError, match="finite"):
        cache.save(dataset, 1, KEY_A, torch.full((2, 2), float("nan")))


def test_other_episode_or_encoder_key_is_a_miss(tmp_path, dataset):
    cache = DemoFeatureCache(tmp_path / "cache")
    cache.save(dataset, 0, KEY_A, _features())
    assert cache.load(dataset, 1, KEY_A) is None
    assert cache.load(dataset, 0, KEY_B) is None
    same_prefix = KEY_A[:16] + "f" * 48  # same file path, other full key: the metadata catches it
    assert cache.path(dataset, 0, same_prefix) == cache.path(dataset, 0, KEY_A)
    assert cache.load(dataset, 0, same_prefix) is None


def test_dataset_change_invalidates(tmp_path, dataset):
    cache = DemoFeatureCache(tmp_path / "cache")
    cache.save(dataset, 0, KEY_A, _features())
    fp = cache.dataset_fingerprint(dataset)
    moved = Path(shutil.copytree(dataset, tmp_path / "moved"))  # copy2 keeps sizes and mtimes
    assert cache.dataset_fingerprint(moved) == fp and cache.load(moved, 0, KEY_A) is not None

    info = dataset / "meta" / "info.json"
    info_data = json.loads(info.read_text())
    info_data["fps"] = info_data["fps"] + 1
    info.write_text(json.dumps(info_data))
    assert cache.dataset_fingerprint(dataset) != fp
    assert cache.load(dataset, 0, KEY_A) is None

    data_file = next((moved / "data").rglob("*.parquet"))
    stat = data_file.stat()
    os.utime(data_file, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))  # rewritten data file
    assert cache.dataset_fingerprint(moved) != fp
    assert cache.load(moved, 0, KEY_A) is None


def test_episodes_metadata_change_invalidates(tmp_path, dataset):
    cache = DemoFeatureCache(tmp_path / "cache")
    fp = cache.dataset_fingerprint(dataset)
    episodes = next((dataset / "meta" / "episodes").rglob("*.parquet"))
    stat = episodes.stat()
    episodes.write_bytes(episodes.read_bytes() + b"\0")
    os.utime(episodes, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert cache.dataset_fingerprint(dataset) != fp


def test_not_a_dataset(tmp_path):
    with pytest.raises(DatasetError, match=r"info\.json"):
        DemoFeatureCache(tmp_path).dataset_fingerprint(tmp_path)


def test_failed_write_keeps_the_old_file_and_leaves_no_temp(tmp_path, dataset, monkeypatch):
    cache = DemoFeatureCache(tmp_path / "cache")
    old = _features(seed=1)
    path = cache.save(dataset, 0, KEY_A, old)

    def crash(tensors, filename, metadata=None):
        Path(filename).write_bytes(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(demo_cache, "save_file", crash)
    with pytest.raises(OSError, match="disk full"):
        cache.save(dataset, 0, KEY_A, _features(seed=2))
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]
    torch.testing.assert_close(cache.load(dataset, 0, KEY_A), old.half().float())


def test_corrupt_file_is_a_miss(tmp_path, dataset):
    cache = DemoFeatureCache(tmp_path / "cache")
    path = cache.save(dataset, 0, KEY_A, _features())
    path.write_bytes(path.read_bytes()[:40])
    assert cache.load(dataset, 0, KEY_A) is None


def test_load_or_compute_encodes_once(tmp_path, dataset):
    cache = DemoFeatureCache(tmp_path / "cache")
    calls = []

    def compute() -> torch.Tensor:
        calls.append(1)
        return _features(seed=3)

    first = cache.load_or_compute(dataset, 2, KEY_A, compute)
    second = cache.load_or_compute(dataset, 2, KEY_A, compute)
    assert len(calls) == 1
    torch.testing.assert_close(first, second, atol=0, rtol=0)
    torch.testing.assert_close(first, _features(seed=3).half().float(), atol=0, rtol=0)


def test_feature_key_and_default_dir(tmp_path, monkeypatch):
    assert feature_key(KEY_A) == KEY_A
    front, side = feature_key(KEY_A, camera="front"), feature_key(KEY_A, camera="side")
    assert len({KEY_A, front, side}) == 3 and front == feature_key(KEY_A, camera="front")
    monkeypatch.setenv("DCVLA_CACHE_DIR", str(tmp_path / "c"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("DCVLA_CACHE_DIR")
    assert default_cache_dir() == Path.home() / ".cache" / "dcvla" / "demo_features"
