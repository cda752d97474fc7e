"""A small Forward Skill Dynamics (FSD) objective to train the ISD without the official weights.

UniSkill trains the ISD jointly with an image-editing diffusion model (InstructPix2Pix, SD-1.5 UNet) that
renders frame ``t + k`` from frame ``t`` conditioned on the ISD's skill token. That model is about a
billion parameters and its weights cannot be used here, so this module keeps the *objective* (the skill is
whatever the ISD must tell a decoder for it to predict the future frame from the current one) with a
small deterministic predictor: a conv encoder-decoder over frame ``t`` whose bottleneck is FiLM-modulated
by the ISD's skill token (``InverseSkillDynamics.skill_token``, the FSD conditioning token), trained with
an L1 pixel loss on frame ``t + k``. ISD and predictor train jointly; the depth model stays frozen.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from backbones.uniskill.isd import InverseSkillDynamics


def _block(cin: int, cout: int, down: bool) -> nn.Sequential:
    """Conv 3x3 (stride 2 when ``down``) + GroupNorm + SiLU."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=2 if down else 1, padding=1), nn.GroupNorm(8, cout), nn.SiLU()
    )


class FuturePredictor(nn.Module):
    """Predicts frame ``t + k`` from frame ``t`` and a skill conditioning token (FiLM at the bottleneck).

    Args:
        cond_dim: Width of the conditioning token (the ISD's ``out_dim``).
        resolution: Square side the frames are resized to (a multiple of 8).
        width: Channels of the first encoder stage (doubled at each of the 3 downsamplings).
    """

    def __init__(self, cond_dim: int, resolution: int = 64, width: int = 32) -> None:
        super().__init__()
        if resolution % 8:
            raise ValueError(f"resolution must be a multiple of 8, got {resolution}")
        self.resolution = resolution
        c1, c2, c3 = width, 2 * width, 4 * width
        self.enc = nn.ModuleList([_block(3, c1, True), _block(c1, c2, True), _block(c2, c3, True)])
        self.film = nn.Linear(cond_dim, 2 * c3)
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)
        self.mid = _block(c3, c3, False)
        self.dec = nn.ModuleList(
            [_block(c3 + c3, c2, False), _block(c2 + c2, c1, False), _block(c1 + c1, c1, False)]
        )
        self.out = nn.Conv2d(c1, 3, 3, padding=1)

    def to_unit(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 ``(B, 3, H, W)`` -> float ``(B, 3, R, R)`` in [0, 1]."""
        x = frames.float() / 255.0
        size = (self.resolution, self.resolution)
        return F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)

    def forward(self, frame_t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Predicted frame ``t + k``.

        Args:
            frame_t: ``(B, 3, H, W)`` uint8.
            cond: ``(B, cond_dim)`` skill conditioning token.

        Returns:
            ``(B, 3, R, R)`` float in [0, 1] (the input frame plus a predicted change).
        """
        x0 = self.to_unit(frame_t)
        skips, x = [], x0
        for block in self.enc:
            x = block(x)
            skips.append(x)
        scale, shift = self.film(cond).chunk(2, dim=-1)
        x = self.mid(x * (1 + scale[..., None, None]) + shift[..., None, None])
        for block, skip in zip(self.dec, reversed(skips), strict=True):
            x = block(torch.cat([x, skip], dim=1))
            x = F.interpolate(x, scale_factor=2, mode="nearest")
        return (x0 + self.out(x)).clamp(0, 1)


def fsd_loss(
    isd: InverseSkillDynamics, predictor: FuturePredictor, frame_t: torch.Tensor, frame_tk: torch.Tensor
) -> torch.Tensor:
    """L1 between the predicted and the real frame ``t + k`` (scalar), through the ISD's skill token.

    Args:
        isd: The trainable ISD (``frozen=False``).
        predictor: The future-frame predictor.
        frame_t: ``(B, 3, H, W)`` uint8.
        frame_tk: ``(B, 3, H, W)`` uint8.
    """
    skill = isd(frame_t, frame_tk)  # (B, 64)
    cond = isd.skill_token(skill)[:, 0]  # (B, out_dim)
    prediction = predictor(frame_t, cond)
    return F.l1_loss(prediction, predictor.to_unit(frame_tk))


@dataclass
class FSDHistory:
    """Per-step training record."""

    loss: list[float] = field(default_factory=list)  # FSD L1 loss per step


def fsd_optimizer(
    isd: InverseSkillDynamics, predictor: FuturePredictor, lr: float = 1e-4
) -> torch.optim.Optimizer:
    """AdamW (weight decay 0.01) over the trainable ISD and predictor parameters.

    Args:
        isd: The trainable ISD.
        predictor: The future-frame predictor.
        lr: Learning rate.
    """
    params = [p for p in (*isd.parameters(), *predictor.parameters()) if p.requires_grad]
    return torch.optim.AdamW(params, lr=lr, weight_decay=0.01)


def train_isd_fsd(
    isd: InverseSkillDynamics,
    predictor: FuturePredictor,
    pairs: Iterator[tuple[torch.Tensor, torch.Tensor]],
    steps: int,
    lr: float = 1e-4,
    on_step: Callable[[int, float], None] | None = None,
    optimizer: torch.optim.Optimizer | None = None,
    start_step: int = 0,
) -> FSDHistory:
    """Train the ISD and the predictor jointly with :func:`fsd_loss` (AdamW; the depth model stays frozen).

    Args:
        isd: A trainable ISD (built with ``ISDConfig(frozen=False)``).
        predictor: The future-frame predictor.
        pairs: Batches ``(frame_t, frame_tk)``, uint8 ``(B, 3, H, W)`` each.
        steps: Optimizer steps.
        lr: Learning rate.
        on_step: Called with ``(step, loss)`` after each step (0-based ``step``).
        optimizer: The optimizer to step (default: a new :func:`fsd_optimizer`); pass one to resume.
        start_step: Steps already taken (resume): trains the steps ``start_step .. steps - 1`` (0-based).

    Returns:
        The loss history.
    """
    if isd.config.frozen:
        raise ValueError("the ISD is frozen: build it with ISDConfig(frozen=False) to train it")
    opt = optimizer if optimizer is not None else fsd_optimizer(isd, predictor, lr)
    isd.train()
    predictor.train()
    history = FSDHistory()
    for step in range(start_step, steps):
        frame_t, frame_tk = next(pairs)
        loss = fsd_loss(isd, predictor, frame_t, frame_tk)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        history.loss.append(float(loss.detach()))
        if on_step is not None:
            on_step(step, history.loss[-1])
    isd.eval()
    predictor.eval()
    return history
