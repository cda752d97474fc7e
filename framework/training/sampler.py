"""A deterministic, resumable, shardable sample order for training."""

from __future__ import annotations

from collections.abc import Iterator

import torch
from torch.utils.data import Sampler


class ResumableSampler(Sampler[int]):
    """Endless stream of sample indices: a fresh permutation per epoch, sharded over processes.

    The stream is a pure function of ``(num_samples, seed, rank, world_size)``, so a run resumed from a
    checkpoint continues exactly where it stopped by skipping ``start`` indices of its own shard, however
    far the DataLoader workers had prefetched when it was interrupted.

    Args:
        num_samples: Dataset length.
        seed: Seed of the permutations (epoch ``e`` uses ``seed * 1_000_003 + e``).
        rank: This process's index.
        world_size: Number of processes; each takes every ``world_size``-th index of a permutation.
        start: Indices of this shard already consumed (restored from a checkpoint).
    """

    def __init__(
        self, num_samples: int, seed: int, rank: int = 0, world_size: int = 1, start: int = 0
    ) -> None:
        if num_samples <= 0:
            raise ValueError(f"cannot sample from an empty dataset (num_samples={num_samples})")
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} out of range for world_size {world_size}")
        self.num_samples = num_samples
        self.seed = seed
        self.rank = rank
        self.world_size = world_size
        self.start = start

    @property
    def per_epoch(self) -> int:
        """Indices this shard yields per epoch (the permutation is padded to a multiple of world_size)."""
        return -(-self.num_samples // self.world_size)

    def epoch_indices(self, epoch: int) -> list[int]:
        """This shard's indices for ``epoch``."""
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch)
        order = torch.randperm(self.num_samples, generator=generator)
        padded = self.per_epoch * self.world_size
        if padded > self.num_samples:
            order = torch.cat([order, order[: padded - self.num_samples]])
        return order[self.rank :: self.world_size].tolist()

    def __iter__(self) -> Iterator[int]:
        epoch, offset = divmod(self.start, self.per_epoch)
        while True:
            yield from self.epoch_indices(epoch)[offset:]
            epoch, offset = epoch + 1, 0
