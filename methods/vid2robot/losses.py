"""The SigLIP-style sigmoid contrastive loss of Vid2Robot's VVCL and VTCL, and its positive-pair masks."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F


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
    logits = logit_scale.exp() * (z1 @ z2.t()) + logit_bias
    labels = positives.to(logits.dtype) * 2 - 1
    return -F.logsigmoid(labels * logits).sum() / batch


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
