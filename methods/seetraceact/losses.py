"""The visual trace losses of SeeTraceAct (paper §3.3, Eqs. 2-4).

For one static view, ``N`` trace points per sample, predictions ``y_hat`` and targets ``y`` in normalized
image coordinates and validity targets ``m`` (1 = the point lies in the image, in front of the camera):

    L_reg   = sum_n m_n |y_hat_n - y_n|_1 / max(1, sum_n m_n)      (per sample, then the batch mean)
    L_valid = mean_n BCE(m_hat_n, m_n)                              (per sample, then the batch mean)
    L_trace = L_reg + lambda_valid * L_valid,   computed per view and averaged over views.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def masked_l1_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Eq. 2 for one view.

    Args:
        pred: ``(B, N, C)`` predicted points.
        target: ``(B, N, C)`` target points.
        mask: ``(B, N)`` 1 where the point is supervised (valid), 0 elsewhere.

    Returns:
        Scalar: per-sample ``sum_n m_n |pred_n - target_n|_1 / max(1, sum_n m_n)``, averaged over B.
    """
    mask = mask.to(pred.dtype)
    per_point = (pred - target).abs().sum(dim=-1)  # (B, N): L1 norm of each point
    per_sample = (per_point * mask).sum(dim=1) / mask.sum(dim=1).clamp(min=1.0)
    return per_sample.mean()


def validity_bce_loss(logits: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Eq. 3 for one view: ``mean_n BCE(sigmoid(logits_n), valid_n)``, averaged over the batch.

    Args:
        logits: ``(B, N)`` validity logits.
        valid: ``(B, N)`` 0/1 validity targets.
    """
    return F.binary_cross_entropy_with_logits(logits, valid.to(logits.dtype))


BEHIND_CAMERA_BOUND = 10.0  # |u - 0.5| or |v - 0.5| beyond this: a behind-camera label (see in_front_mask)


def in_front_mask(target_uv: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """1 where a trace label is a point in front of the camera (on- or off-screen), 0 behind it.

    The dataset stores no depth: a point behind the camera has an invalid flag and its ``(u, v)`` divided
    by ``DEPTH_EPS`` = 1e-6 m instead of its depth (``framework.data.traces``), i.e. ``|u - 0.5|`` about
    ``f / W * |c_x| * 1e6``: beyond :data:`BEHIND_CAMERA_BOUND` for any point more than ~2e-5 m off the
    optical axis (f ~ W); an invalid label inside the image can only be behind the camera. So: valid, or
    off-screen within the bound (and finite).

    Args:
        target_uv: ``(..., 2)`` targets.
        valid: ``(...)`` 0/1 validity targets.

    Returns:
        ``(...)`` float mask.
    """
    offset = (target_uv - 0.5).abs()
    off_screen = (offset > 0.5).any(dim=-1)
    near = torch.isfinite(target_uv).all(dim=-1) & (offset <= BEHIND_CAMERA_BOUND).all(dim=-1)
    return ((valid > 0.5) | (off_screen & near)).to(target_uv.dtype)


def trace_losses_2d(
    pred_uv: torch.Tensor,
    target_uv: torch.Tensor,
    valid: torch.Tensor,
    logits: torch.Tensor | None,
    unsupervised_targets: str = "in_front",
) -> dict[str, torch.Tensor]:
    """L_reg and L_valid averaged over views.

    With ``logits`` None (the "w/o validity head" ablation) there is no validity term and, by
    ``unsupervised_targets``: ``in_front`` (the paper's reading) regresses every point in front of the
    camera (:func:`in_front_mask`) against its unclipped target, off-screen ones included; ``clipped``
    regresses every point against its target clipped to ``[0, 1]``.

    Args:
        pred_uv: ``(B, N, V, 2)`` predicted normalized coordinates.
        target_uv: ``(B, N, V, 2)`` targets.
        valid: ``(B, N, V)`` 0/1 validity targets.
        logits: ``(B, N, V)`` validity logits, or None.
        unsupervised_targets: ``"in_front"`` or ``"clipped"`` (read only without ``logits``).

    Returns:
        ``{"trace_reg": mean_v L_reg_v}`` plus ``{"trace_valid": mean_v L_valid_v}`` with a validity head.
    """
    views = pred_uv.shape[2]
    if logits is None:
        if unsupervised_targets == "clipped":
            target = target_uv.clamp(0.0, 1.0)
            mask = torch.ones_like(valid, dtype=pred_uv.dtype)
        elif unsupervised_targets == "in_front":
            mask = in_front_mask(target_uv, valid)
            target = torch.where(mask.unsqueeze(-1) > 0, target_uv, torch.zeros_like(target_uv))
        else:
            raise ValueError(
                f"unsupervised_targets {unsupervised_targets!r}: expected 'in_front' or 'clipped'"
            )
        reg = [masked_l1_loss(pred_uv[:, :, v], target[:, :, v], mask[:, :, v]) for v in range(views)]
        return {"trace_reg": torch.stack(reg).mean()}
    reg = [masked_l1_loss(pred_uv[:, :, v], target_uv[:, :, v], valid[:, :, v]) for v in range(views)]
    bce = [validity_bce_loss(logits[:, :, v], valid[:, :, v]) for v in range(views)]
    return {"trace_reg": torch.stack(reg).mean(), "trace_valid": torch.stack(bce).mean()}
