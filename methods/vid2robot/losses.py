"""The SigLIP-style sigmoid contrastive loss of Vid2Robot's VVCL and VTCL, and its positive-pair masks."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F

from framework.core.shard import WHOLE_BATCH, BatchShard


def sigmoid_contrastive_loss(
    z1: torch.Tensor,
    z2: torch.Tensor,
    logit_scale: torch.Tensor,
    logit_bias: torch.Tensor,
    positives: torch.Tensor | None = None,
) -> torch.Tensor:
    """``sigma'(Z1, Z2) = -(1/B) sum_ij log sigmoid(y_ij (exp(t') Z1_i . Z2_j + b))``.

    Args:
        z1: ``(B, d)`` embeddings (L2-normalized by the caller).
        z2: ``(B, d)`` embeddings (L2-normalized by the caller).
        logit_scale: Scalar ``t'``; the temperature is ``tau = exp(t')``.
        logit_bias: Scalar ``b``.
        positives: ``(B, B)`` bool, True where ``(i, j)`` is a positive pair (``y_ij = +1``, else -1);
            None: the identity (SigLIP's ``y = 2 I - 1``).

    Returns:
        Scalar loss (summed over all ``B^2`` pairs, divided by ``B``).
    """
    if z1.ndim != 2 or z1.shape != z2.shape:
        raise ValueError(f"z1 and z2 must both be (B, d), got {tuple(z1.shape)} and {tuple(z2.shape)}")
    batch = z1.shape[0]
    if positives is None:
        positives = torch.eye(batch, dtype=torch.bool, device=z1.device)
    if positives.shape != (batch, batch):
        raise ValueError(f"positives must be ({batch}, {batch}), got {tuple(positives.shape)}")
    return _pair_losses(z1, z2, logit_scale, logit_bias, positives).sum() / batch


def global_sigmoid_contrastive_loss(
    z1: torch.Tensor,
    z2: torch.Tensor,
    logit_scale: torch.Tensor,
    logit_bias: torch.Tensor,
    positives: torch.Tensor | None = None,
    shard: BatchShard = WHOLE_BATCH,
) -> torch.Tensor:
    """:func:`sigmoid_contrastive_loss` over the global batch when ``shard`` holds only part of it.

    Every pair ``(i, j)`` of the global batch's ``B`` rows counts, as with one process. Process ``r``
    gathers every row (detached) and returns ``N / B`` times the sum over *its* rows ``i`` against all
    columns ``j`` (gradient to its ``z1_i``, its own ``z2_j`` columns, ``t'`` and ``b``), plus a term whose
    value is 0 and whose gradient is the other rows' pairs with its own columns (gradient to its ``z2_j``
    only). So the mean over processes of the returned values is the global loss, and DDP's averaged
    gradients are its gradients (no gradient has to cross processes: gloo has no reduce-scatter). With one
    process this is :func:`sigmoid_contrastive_loss`.

    Args:
        z1: ``(b, d)`` this process's embeddings (L2-normalized by the caller).
        z2: ``(b, d)`` this process's embeddings paired with ``z1`` row by row.
        logit_scale: Scalar ``t'``.
        logit_bias: Scalar ``b``.
        positives: ``(B, B)`` bool over the global batch in gather order (:func:`global_positives`);
            None: only ``(i, i)``.
        shard: This process's rows of the global batch (``B = count * b``).

    Returns:
        Scalar, this process's part of the global loss.
    """
    batch = z1.shape[0]
    if z1.ndim != 2 or z1.shape != z2.shape:
        raise ValueError(f"z1 and z2 must both be (b, d), got {tuple(z1.shape)} and {tuple(z2.shape)}")
    if shard.count == 1:
        return sigmoid_contrastive_loss(z1, z2, logit_scale, logit_bias, positives)
    total = shard.count * batch
    if positives is None:
        positives = torch.eye(total, dtype=torch.bool, device=z1.device)
    if positives.shape != (total, total):
        raise ValueError(
            f"positives must be ({total}, {total}) over the global batch, got {tuple(positives.shape)}"
        )
    z1, z2 = z1.float(), z2.float()
    mine = shard.local_rows(batch)
    all_z1, all_z2 = shard.gather(z1), shard.gather(z2)
    columns = torch.cat([all_z2[: mine.start], z2, all_z2[mine.stop :]])  # own columns keep their gradient
    own_rows = _pair_losses(z1, columns, logit_scale, logit_bias, positives[mine]).sum()
    other_rows = torch.cat([all_z1[: mine.start], all_z1[mine.stop :]])
    other_positives = torch.cat([positives[: mine.start, mine], positives[mine.stop :, mine]])
    own_columns = _pair_losses(
        other_rows, z2, logit_scale.detach(), logit_bias.detach(), other_positives
    ).sum()
    return (own_rows + own_columns - own_columns.detach()) / batch  # N / B = 1 / b


def _pair_losses(
    rows: torch.Tensor,
    columns: torch.Tensor,
    logit_scale: torch.Tensor,
    logit_bias: torch.Tensor,
    positives: torch.Tensor,
) -> torch.Tensor:
    """``(R, C)`` terms ``-log sigmoid(y_ij (exp(t') rows_i . columns_j + b))`` (``y = +1`` on positives)."""
    logits = logit_scale.exp() * (rows @ columns.t()) + logit_bias
    labels = positives.to(logits.dtype) * 2 - 1
    return -F.logsigmoid(labels * logits)


def same_value_positives(values: torch.Tensor | Sequence[object]) -> torch.Tensor:
    """``(B, B)`` bool: True where samples ``i`` and ``j`` share a value (episode index, instruction).

    Args:
        values: ``(B,)`` tensor or ``B`` hashable values.
    """
    if isinstance(values, torch.Tensor):
        flat = values.reshape(-1)
        return flat[:, None] == flat[None, :]
    ids = {}
    codes = torch.tensor([ids.setdefault(v, len(ids)) for v in values])
    return codes[:, None] == codes[None, :]


def global_positives(keys: torch.Tensor | Sequence[object], shard: BatchShard = WHOLE_BATCH) -> torch.Tensor:
    """:func:`same_value_positives` over the global batch: every process's keys, in gather order.

    Args:
        keys: ``(b,)`` tensor or ``b`` hashable values of this process's rows (episode ids, instructions).
        shard: This process's rows of the global batch.

    Returns:
        ``(B, B)`` bool, ``B = count * b`` (``(b, b)`` with one process).
    """
    local = keys.reshape(-1).tolist() if isinstance(keys, torch.Tensor) else list(keys)
    return same_value_positives(shard.gather_objects(local))
