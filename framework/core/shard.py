"""A process's share of the global training batch, so that splitting a batch over processes changes nothing.

Under data parallelism (``torchrun`` / ``accelerate launch``), process ``index`` of ``count`` holds rows
``index, index + count, index + 2 * count, ...`` of each step's global batch (the order
:class:`~framework.training.sampler.ResumableSampler` deals them). :class:`BatchShard` makes the two
things a loss computes from the whole batch independent of that split:

- random draws (flow-matching noise and times): every process draws the global batch's values from the
  same generator and keeps its own rows, so sample ``j`` of a step gets the same noise whether one process
  holds the batch or several do, and every generator advances alike;
- a masked mean ``sum(x * mask) / sum(mask)``: the denominator is summed over every process, so that the
  mean of the per-process losses (what DDP's gradient average differentiates) is the global batch's mean;
- a loss over pairs of the batch's rows (a contrastive loss): :meth:`BatchShard.gather` and
  :meth:`BatchShard.gather_objects` give every process the global batch's rows (detached), the loss pairs
  its own rows with all of them (e.g. :func:`methods.vid2robot.losses.global_sigmoid_contrastive_loss`).

With ``count == 1`` (one process) both are exactly the single-process computation.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class BatchShard:
    """Rows ``index::count`` of each step's global batch.

    Attributes:
        index: This process's rank.
        count: Number of processes sharing the batch (the world size).
    """

    index: int = 0  # this process's rank
    count: int = 1  # processes sharing each global batch

    def __post_init__(self) -> None:
        if not 0 <= self.index < self.count:
            raise ValueError(f"BatchShard: index {self.index} out of range for count {self.count}")

    def randn(
        self, shape: tuple[int, ...], generator: torch.Generator | None, device: torch.device
    ) -> torch.Tensor:
        """This shard's rows of ``N(0, 1)`` draws for the global batch.

        Args:
            shape: ``(b, ...)``, the local batch's shape (``b`` rows of this process).
            generator: Source of randomness (None: the global torch RNG); its device is used when given.
            device: Where to draw without a generator.

        Returns:
            ``(b, ...)`` float32 on the generator's device (else ``device``).
        """
        where = generator.device if generator is not None else device
        full = torch.randn((shape[0] * self.count, *shape[1:]), generator=generator, device=where)
        return full[self.index :: self.count]

    def rand(self, batch: int, generator: torch.Generator | None, device: torch.device) -> torch.Tensor:
        """This shard's ``(batch,)`` rows of ``U[0, 1)`` draws for the global batch (see :meth:`randn`)."""
        where = generator.device if generator is not None else device
        full = torch.rand(batch * self.count, generator=generator, device=where)
        return full[self.index :: self.count]

    def global_sum(self, value: torch.Tensor) -> torch.Tensor:
        """``value`` summed over the processes sharing the batch (itself for one process); not differentiated.

        Args:
            value: A tensor of any shape (e.g. a mask count); detached before the sum.
        """
        total = value.detach().clone()
        if self.count > 1:
            dist = self._distributed()
            dist.all_reduce(total, op=dist.ReduceOp.SUM)
        return total

    def masked_mean(self, weighted_sum: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        """This shard's part of the global masked mean ``sum(x * mask) / sum(mask)``.

        The mean over processes of the returned values (what DDP's averaged gradients differentiate, and
        what the training loop logs) equals the global batch's masked mean.

        Args:
            weighted_sum: Scalar ``sum(x * mask)`` over this shard's rows.
            weight: Scalar ``sum(mask)`` over this shard's rows.

        Returns:
            Scalar ``count * weighted_sum / max(global sum(mask), 1)``.
        """
        return weighted_sum * self.count / self.global_sum(weight).clamp(min=1.0)

    def local_rows(self, rows: int) -> slice:
        """Where this process's ``rows`` rows lie in :meth:`gather`'s output (rank order)."""
        return slice(self.index * rows, (self.index + 1) * rows)

    def gather(self, value: torch.Tensor) -> torch.Tensor:
        """Every process's ``value`` concatenated along dim 0 in rank order, detached (no gradient back).

        Args:
            value: ``(b, ...)``, this process's rows; every process must hold the same shape.

        Returns:
            ``(count * b, ...)``; rows :meth:`local_rows` are ``value`` itself (detached).
        """
        if self.count == 1:
            return value.detach()
        dist = self._distributed()
        parts = [torch.empty_like(value) for _ in range(self.count)]
        dist.all_gather(parts, value.detach().contiguous())
        return torch.cat(parts, dim=0)

    def gather_objects(self, values: list) -> list:
        """Every process's list of picklable ``values`` concatenated in rank order (e.g. instructions)."""
        if self.count == 1:
            return list(values)
        dist = self._distributed()
        parts: list = [None] * self.count
        dist.all_gather_object(parts, list(values))
        return [v for part in parts for v in part]

    def _distributed(self):
        """``torch.distributed``, checked to hold the launcher's process group."""
        import torch.distributed as dist

        if not dist.is_available() or not dist.is_initialized():
            raise RuntimeError(
                f"BatchShard(count={self.count}) needs torch.distributed initialized (the launcher's "
                "process group)"
            )
        return dist


WHOLE_BATCH = BatchShard()  # one process holds the whole batch
