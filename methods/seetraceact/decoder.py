"""The visibility-aware trace decoder (training only): regression head + validity head."""

from __future__ import annotations

import torch
from torch import nn


class TraceDecoder(nn.Module):
    """Decodes the visual latent plan z into future end-effector traces.

    A shared trunk (LayerNorm, Linear, GELU) reads each of the N query states; the regression head gives,
    for every static view, normalized image coordinates (sigmoid, in ``[0, 1]``) — or, in the 3-D
    ablation, one normalized world-frame point; the validity head gives one logit per view.

    Args:
        width: Width of z (the VLM width D).
        hidden: Trunk width.
        num_views: Static camera views V (2-D mode).
        mode: ``"2d"`` (per-view image coordinates) or ``"3d"`` (world-frame points).
        validity_head: Build the validity head (2-D mode only).
    """

    def __init__(self, width: int, hidden: int, num_views: int, mode: str, validity_head: bool) -> None:
        super().__init__()
        if mode not in ("2d", "3d"):
            raise ValueError(f"mode must be '2d' or '3d', got {mode!r}")
        self.mode = mode
        self.num_views = num_views
        self.trunk = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, hidden), nn.GELU())
        self.regression = nn.Linear(hidden, num_views * 2 if mode == "2d" else 3)
        self.validity = nn.Linear(hidden, num_views) if mode == "2d" and validity_head else None

    def forward(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Decode the plan.

        Args:
            z: ``(B, N, D)`` final states of the query tokens.

        Returns:
            2-D: ``uv`` ``(B, N, V, 2)`` in ``[0, 1]`` and validity logits ``(B, N, V)`` (None without the
            validity head). 3-D: points ``(B, N, 3)`` and None.
        """
        h = self.trunk(z.float())
        out = self.regression(h)
        if self.mode == "3d":
            return out, None
        uv = torch.sigmoid(out.unflatten(-1, (self.num_views, 2)))
        logits = self.validity(h) if self.validity is not None else None
        return uv, logits
