"""Vid2Robot's contrastive loss under data parallelism pairs the rows of the global batch.

Two real gloo processes (torch.multiprocessing) each hold rows ``rank::2`` of a batch of 6, compute
:func:`global_sigmoid_contrastive_loss` on their rows and average the gradients as DDP does. The reference is
the whole batch's :func:`sigmoid_contrastive_loss` in this process (its by-hand check is in
test_vid2robot.py): the mean of the two losses and the averaged gradients must equal it and its gradients.
"""

from __future__ import annotations

import socket

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
import torch.nn.functional as F

from framework.core.shard import BatchShard
from methods.vid2robot.losses import (
    global_positives,
    global_sigmoid_contrastive_loss,
    same_value_positives,
    sigmoid_contrastive_loss,
)

WORLD = 2
BATCH = 6  # global rows; each process holds 3
KEYS = ["pick", "push", "push", "pick", "open", "pick"]  # rank 0: pick push open; rank 1: push pick pick


def _inputs() -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    return {
        "x1": torch.randn(BATCH, 5, generator=gen),
        "x2": torch.randn(BATCH, 5, generator=gen),
        "weight": torch.randn(5, 4, generator=gen),  # shared by both sides, as Vid2Robot's heads are
        "scale": torch.tensor(0.7),
        "bias": torch.tensor(-1.5),
    }


def _loss_and_grads(inputs, rows, loss_fn) -> tuple[float, dict[str, torch.Tensor]]:
    weight = inputs["weight"].clone().requires_grad_(True)
    scale = inputs["scale"].clone().requires_grad_(True)
    bias = inputs["bias"].clone().requires_grad_(True)
    z1 = F.normalize(inputs["x1"][rows] @ weight, dim=-1)
    z2 = F.normalize(inputs["x2"][rows] @ weight, dim=-1)
    loss = loss_fn(z1, z2, scale, bias)
    loss.backward()
    return loss.item(), {"weight": weight.grad, "scale": scale.grad, "bias": bias.grad}


def _worker(rank: int, port: int, keys: list | None, results) -> None:
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=WORLD)
    try:
        shard = BatchShard(rank, WORLD)
        rows = torch.arange(rank, BATCH, WORLD)
        local_keys = None if keys is None else [keys[i] for i in rows.tolist()]
        positives = None if local_keys is None else global_positives(local_keys, shard)

        def sharded(z1, z2, scale, bias):
            return global_sigmoid_contrastive_loss(z1, z2, scale, bias, positives, shard)

        def per_process(z1, z2, scale, bias):  # the former behaviour: pairs within this process's rows only
            own = None if local_keys is None else same_value_positives(local_keys)
            return sigmoid_contrastive_loss(z1, z2, scale, bias, own)

        out = {}
        for name, fn in (("global", sharded), ("per_process", per_process)):
            loss, grads = _loss_and_grads(_inputs(), rows, fn)
            value = torch.tensor(loss)
            dist.all_reduce(value)
            for grad in grads.values():  # DDP: the mean of the processes' gradients
                dist.all_reduce(grad)
                grad /= WORLD
            out[name] = (value.item() / WORLD, {k: g.tolist() for k, g in grads.items()})
        if rank == 0:
            results.put(out)  # plain lists: a tensor in the queue would need this process alive
    finally:
        dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _two_processes(keys: list | None) -> dict:
    ctx = mp.get_context("spawn")
    results = ctx.Queue()
    mp.start_processes(_worker, args=(_free_port(), keys, results), nprocs=WORLD, start_method="spawn")
    out = results.get(timeout=60)
    return {
        name: (loss, {k: torch.tensor(g) for k, g in grads.items()}) for name, (loss, grads) in out.items()
    }


@pytest.mark.parametrize("keys", [KEYS, None], ids=["same-instruction positives", "identity"])
def test_two_processes_compute_the_global_batch_loss_and_gradients(keys) -> None:
    positives = None if keys is None else same_value_positives(keys)
    expected_loss, expected = _loss_and_grads(
        _inputs(),
        torch.arange(BATCH),
        lambda z1, z2, scale, bias: sigmoid_contrastive_loss(z1, z2, scale, bias, positives),
    )
    out = _two_processes(keys)
    loss, grads = out["global"]
    assert loss == pytest.approx(expected_loss, rel=1e-5)
    for name, grad in grads.items():
        torch.testing.assert_close(grad, expected[name], rtol=1e-5, atol=1e-6, msg=name)
    # pairs within each process only (B/N negatives, no cross-process positives) give another loss
    stale_loss, stale = out["per_process"]
    assert abs(stale_loss - expected_loss) > 1e-2
    assert (stale["weight"] - expected["weight"]).abs().max() > 1e-3


def test_one_process_is_the_plain_loss() -> None:
    z1 = F.normalize(torch.randn(4, 3), dim=-1)
    z2 = F.normalize(torch.randn(4, 3), dim=-1)
    scale, bias = torch.tensor(1.0), torch.tensor(-2.0)
    keys = torch.tensor([7, 7, 1, 2])
    assert torch.equal(global_positives(keys), same_value_positives(keys))
    expected = sigmoid_contrastive_loss(z1, z2, scale, bias, same_value_positives(keys))
    torch.testing.assert_close(
        global_sigmoid_contrastive_loss(z1, z2, scale, bias, global_positives(keys)), expected
    )
    torch.testing.assert_close(
        global_sigmoid_contrastive_loss(z1, z2, scale, bias), sigmoid_contrastive_loss(z1, z2, scale, bias)
    )


def test_positives_must_cover_the_global_batch() -> None:
    z = torch.zeros(3, 2)
    with pytest.raises(ValueError, match=r"positives must be \(6, 6\) over the global batch"):
        global_sigmoid_contrastive_loss(
            z, z, torch.tensor(0.0), torch.tensor(0.0), torch.ones(3, 3, dtype=torch.bool), BatchShard(0, 2)
        )
