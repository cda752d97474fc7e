import itertools
import math

import pytest

from framework.training.sampler import ResumableSampler
from framework.training.schedule import lr_factor


def take(sampler: ResumableSampler, n: int) -> list[int]:
    return list(itertools.islice(iter(sampler), n))


def test_each_epoch_is_a_permutation() -> None:
    sampler = ResumableSampler(10, seed=3)
    first, second = take(sampler, 20)[:10], take(sampler, 20)[10:]
    assert sorted(first) == list(range(10)) and sorted(second) == list(range(10))
    assert first != second


def test_resume_continues_the_same_stream() -> None:
    full = take(ResumableSampler(7, seed=1), 30)
    for start in (0, 3, 7, 12, 29):
        assert take(ResumableSampler(7, seed=1, start=start), 30 - start) == full[start:]


def test_shards_cover_each_epoch_without_overlap() -> None:
    shards = [take(ResumableSampler(9, seed=0, rank=r, world_size=3), 3) for r in range(3)]
    assert sorted(i for shard in shards for i in shard) == list(range(9))


def test_invalid_arguments() -> None:
    with pytest.raises(ValueError, match="empty dataset"):
        ResumableSampler(0, seed=0)
    with pytest.raises(ValueError, match="rank 2 out of range"):
        ResumableSampler(5, seed=0, rank=2, world_size=2)


def test_warmup_then_cosine() -> None:
    assert lr_factor(0, 10, 100, "cosine") == pytest.approx(0.1)
    assert lr_factor(9, 10, 100, "cosine") == pytest.approx(1.0)
    assert lr_factor(10, 10, 100, "cosine") == pytest.approx(1.0)
    assert lr_factor(55, 10, 100, "cosine") == pytest.approx(0.5 * (1 + math.cos(math.pi * 0.5)))
    assert lr_factor(100, 10, 100, "cosine") == pytest.approx(0.0)
    assert lr_factor(50, 10, 100, "constant") == 1.0
    assert lr_factor(0, 0, 100, "cosine") == pytest.approx(1.0)
