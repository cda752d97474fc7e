"""Splitting a batch over processes (BatchShard) leaves the flow-matching loss and its gradient unchanged."""

from __future__ import annotations

import pytest
import torch

from framework.core.shard import BatchShard


class _KnownTotal(BatchShard):
    """A shard whose global mask count is given, standing in for the other process's all-reduce."""

    def __init__(self, index: int, count: int, total: float) -> None:
        super().__init__(index, count)
        object.__setattr__(self, "total", total)

    def global_sum(self, value: torch.Tensor) -> torch.Tensor:
        return torch.tensor(self.total)


def _inputs(model, batch: int = 4):
    """Head inputs of ``batch`` samples whose loss masks cover different numbers of steps."""
    gen = torch.Generator().manual_seed(3)
    cfg = model.config
    vl = torch.randn(batch, 5, model.dims.llm_hidden, generator=gen)
    state = torch.randn(batch, 1, cfg.max_state_dim, generator=gen)
    actions = torch.rand(batch, cfg.action_horizon, cfg.max_action_dim, generator=gen) * 2 - 1
    mask = torch.zeros_like(actions)
    for i, steps in enumerate((16, 3, 11, 7)[:batch]):  # real steps per sample (the rest: padding)
        mask[i, :steps, :7] = 1.0
    vl_mask, embodiment = torch.ones(batch, 5, dtype=torch.bool), torch.zeros(batch, dtype=torch.long)
    return vl, vl_mask, state, actions, mask, embodiment


def _loss_and_grads(head, inputs, rows, shard):
    vl, vl_mask, state, actions, mask, emb = (x[rows] for x in inputs)
    head.zero_grad(set_to_none=True)
    loss = head.loss(vl, vl_mask, state, actions, mask, emb, torch.Generator().manual_seed(9), shard)
    loss.backward()
    return loss.detach(), {n: p.grad.clone() for n, p in head.named_parameters() if p.grad is not None}


def test_two_shards_average_to_the_whole_batch(build_tiny) -> None:
    """The mean of the two processes' losses (and gradients, as DDP averages them) is the one-process value
    over the whole batch, although the samples' masks differ (a per-process mask mean would not be)."""
    model = build_tiny()
    head = model.action_head.train()
    inputs = _inputs(model)
    whole, whole_grads = _loss_and_grads(head, inputs, slice(None), BatchShard())
    total = float(inputs[4].sum())
    parts = [_loss_and_grads(head, inputs, slice(r, None, 2), _KnownTotal(r, 2, total)) for r in (0, 1)]
    torch.testing.assert_close((parts[0][0] + parts[1][0]) / 2, whole, rtol=1e-5, atol=1e-6)
    for name, grad in whole_grads.items():
        torch.testing.assert_close((parts[0][1][name] + parts[1][1][name]) / 2, grad, rtol=1e-4, atol=1e-6)


def test_shard_draws_are_rows_of_the_whole_batch_draws() -> None:
    """Process r of 2 gets rows r, r + 2, ... of what one process draws for the whole batch, and the
    generator ends in the same state (the next step's draws agree too)."""
    cpu = torch.device("cpu")
    gen = torch.Generator().manual_seed(4)
    expected_noise = torch.randn((6, 3, 2), generator=gen)
    expected_uniform = torch.rand(6, generator=gen)
    after = torch.rand(1, generator=gen)
    for r in (0, 1):
        shard_gen = torch.Generator().manual_seed(4)
        noise = BatchShard(r, 2).randn((3, 3, 2), shard_gen, cpu)
        uniform = BatchShard(r, 2).rand(3, shard_gen, cpu)
        assert torch.equal(noise, expected_noise[r::2]) and torch.equal(uniform, expected_uniform[r::2])
        assert torch.equal(torch.rand(1, generator=shard_gen), after)


def test_a_shard_of_several_needs_a_process_group() -> None:
    with pytest.raises(RuntimeError, match=r"torch\.distributed"):
        BatchShard(1, 2).global_sum(torch.tensor(3.0))
    with pytest.raises(ValueError, match="out of range"):
        BatchShard(2, 2)
