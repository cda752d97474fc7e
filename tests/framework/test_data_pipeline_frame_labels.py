"""FramePairLabels: per-frame labels of frame pairs, precomputed once per dataset (cached or in memory)."""

from __future__ import annotations

import pickle

import pytest
import torch
from torch import nn

from framework.core.errors import InvalidInputError
from framework.core.method import DataRequirements, FramePairLabels
from framework.data.demo_cache import read_feature_file
from tests.helpers import build_tiny_policy

CAMERA = "observation.images.front"


class MeanPixels(nn.Module):
    """A toy labeller: the mean pixel of each frame of the pair, ``(B, 2)``; counts its calls."""

    def __init__(self, version: str = "a") -> None:
        super().__init__()
        self.version = version
        self.calls = 0

    def forward(self, first: torch.Tensor, last: torch.Tensor) -> torch.Tensor:
        self.calls += 1
        return torch.stack([first.float().mean((1, 2, 3)), last.float().mean((1, 2, 3))], dim=1)

    def cache_key(self) -> str:
        return ("ab" if self.version == "a" else "cd") * 32


class Stub:
    """Just what the sample builder asks of a method."""

    def __init__(self, labeller: nn.Module) -> None:
        self.labeller = labeller

    def cacheable_demo_encoder(self) -> None:
        return None

    def frame_labeller(self, name: str) -> nn.Module:
        assert name == "pair_means"
        return self.labeller


def _requirements(offset: int = 5, **kwargs) -> DataRequirements:
    request = FramePairLabels("pair_means", offset=offset, camera=CAMERA, batch_size=7, **kwargs)
    return DataRequirements(frame_labels=(request,))


def _data(tiny_datasets, tmp_path, cache: bool):
    return build_tiny_policy(tiny_datasets, tmp_path, {"type": "no_demo"}, cache=cache)[2]


@pytest.mark.parametrize("cache", [True, False])
def test_rows_are_the_labeller_on_the_clamped_pair(tiny_datasets, tmp_path, cache) -> None:
    data = _data(tiny_datasets, tmp_path, cache)
    labeller = MeanPixels()
    samples = data.samples_for(_requirements(), Stub(labeller))
    assert labeller.calls > 0
    dataset, start = data.dataset, 0
    for episode in samples.base.episode_indices:
        length = dataset.episode(episode).length
        frames = torch.from_numpy(dataset.read_frames(CAMERA, episode, list(range(length)))).float()
        means = frames.mean((1, 2, 3))
        for t in (0, 3, length - 6, length - 5, length - 1):
            sample = samples[start + t]
            expected = torch.stack([means[t], means[min(t + 5, length - 1)]])
            torch.testing.assert_close(sample["pair_means"], expected)
            assert sample["pair_means"].dtype == torch.float32
            assert bool(sample["pair_means_is_pad"]) == (t + 5 >= length)
        start += length
    files = list((tmp_path / "cache").rglob("*.safetensors"))
    assert len(files) == (len(samples.base.episode_indices) if cache else 0)
    pickle.loads(pickle.dumps(samples))  # DataLoader workers get a copy


def test_cached_tables_are_reused_exactly_and_keyed(tiny_datasets, tmp_path) -> None:
    data = _data(tiny_datasets, tmp_path, cache=True)
    first = data.samples_for(_requirements(), Stub(MeanPixels()))
    files = sorted((tmp_path / "cache").rglob("*.safetensors"))
    assert files and not list((tmp_path / "cache").rglob("*.tmp"))
    table = read_feature_file(files[0])
    assert table.ndim == 2 and table.shape[1] == 2
    again = MeanPixels()
    second = data.samples_for(_requirements(), Stub(again))
    assert again.calls == 0  # every table from the cache
    for i in (0, 7, len(first) - 1):
        assert torch.equal(first[i]["pair_means"], second[i]["pair_means"])
    # another labeller key, offset or resize is another table
    for labeller, requirements in (
        (MeanPixels("b"), _requirements()),
        (MeanPixels(), _requirements(offset=6)),
        (MeanPixels(), _requirements(image_size=16)),
    ):
        data.samples_for(requirements, Stub(labeller))
        assert labeller.calls > 0
    assert len(list((tmp_path / "cache").rglob("*.safetensors"))) == 4 * len(files)


def test_bad_requests_are_input_errors(tiny_datasets, tmp_path) -> None:
    data = _data(tiny_datasets, tmp_path, cache=False)
    clash = DataRequirements(frame_labels=(FramePairLabels("images", offset=1),))
    with pytest.raises(InvalidInputError, match="collide"):
        data.samples_for(clash, Stub(MeanPixels()))
    camera = DataRequirements(
        frame_labels=(FramePairLabels("pair_means", 1, camera="observation.images.frnt"),)
    )
    with pytest.raises(InvalidInputError, match="frnt"):
        data.samples_for(camera, Stub(MeanPixels()))
