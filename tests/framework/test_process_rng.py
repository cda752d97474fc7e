"""Each training process's own global RNG stream (dropout masks), and what a resume restores of it."""

from __future__ import annotations

import random

import numpy as np
import torch

from framework.core.shard import WHOLE_BATCH
from framework.rundir.checkpoint import rng_state
from framework.training.loop import gather_rng_states, process_seed, restore_rng, seed_everything


def _draws() -> tuple[float, float, list[float]]:
    """One value of each global RNG (Python, NumPy, torch)."""
    return random.random(), float(np.random.random()), torch.rand(3).tolist()


def _state_after_seed(seed: int) -> dict:
    seed_everything(seed)
    return rng_state()


def test_rank_0_keeps_the_run_seed_and_every_other_rank_gets_its_own() -> None:
    assert process_seed(7, 0) == 7  # rank 0 of N draws what a 1-process run draws
    seeds = [process_seed(7, r) for r in range(1, 9)]
    assert len(set(seeds)) == 8 and 7 not in seeds and 8 not in seeds  # 8 = seed + 1: the noise generator
    assert all(0 <= s < 2**32 for s in seeds)  # NumPy's global seed range
    assert seeds == [process_seed(7, r) for r in range(1, 9)]  # a pure function of (seed, rank)
    assert process_seed(8, 1) not in seeds
    # the ranks' dropout masks differ: rank 1's first mask is not rank 0's
    masks = []
    for rank in (0, 1):
        seed_everything(process_seed(7, rank))
        masks.append(torch.nn.functional.dropout(torch.ones(4, 64), 0.5, training=True))
    assert not torch.equal(masks[0], masks[1])


def test_a_resume_with_the_same_world_size_restores_each_rank_s_own_state() -> None:
    per_process = [_state_after_seed(process_seed(3, r)) for r in range(2)]
    training_state = {"rng": per_process[0], "rng_per_process": per_process}
    expected = []
    for rank in (0, 1):
        seed_everything(process_seed(3, rank))  # the stream the rank had when it checkpointed
        expected.append(_draws())
    for rank in (0, 1):
        seed_everything(999)
        restore_rng(training_state, rank, 2, seed=3, step=40)
        assert _draws() == expected[rank]
    assert expected[0] != expected[1]


def test_a_resume_with_another_world_size_gives_rank_0_the_saved_state_and_the_others_fresh_streams() -> None:
    saved = _state_after_seed(11)
    one_process = {"rng": saved}  # a 1-process checkpoint has no rng_per_process
    restore_rng(one_process, 0, 2, seed=3, step=40)
    rank0 = _draws()
    restore_rng(one_process, 1, 2, seed=3, step=40)
    rank1 = _draws()
    seed_everything(11)
    assert rank0 == _draws()
    seed_everything(process_seed(3 + 40, 1))
    assert rank1 == _draws()
    two_process = {"rng": saved, "rng_per_process": [saved, saved]}
    restore_rng(two_process, 1, 4, seed=3, step=40)  # saved by 2 processes, resumed by 4
    seed_everything(process_seed(43, 1))
    expected = _draws()
    restore_rng(two_process, 1, 4, seed=3, step=40)
    assert _draws() == expected


def test_one_process_gathers_nothing() -> None:
    assert gather_rng_states(WHOLE_BATCH) is None
