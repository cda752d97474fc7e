"""A small Forward Skill Dynamics (FSD) objective to train the ISD without the official weights.

UniSkill trains the ISD jointly with an image-editing diffusion model (InstructPix2Pix, SD-1.5 UNet) that
renders frame ``t + k`` from frame ``t`` conditioned on the ISD's skill token. That model is about a
billion parameters and its weights cannot be used here, so this module keeps the *objective* (the skill is
whatever the ISD must tell a decoder for it to predict the future frame from the current one) with a
small deterministic predictor: a conv encoder-decoder over frame ``t`` that predicts the *change*
``o_{t+k} - o_t`` (zero-initialised output: it starts as the copy-the-current-frame baseline), its
bottleneck and decoder stages FiLM-modulated by the ISD's skill token (``InverseSkillDynamics.skill_token``,
the FSD conditioning token), trained with a pixel MSE on frame ``t + k``. Frame ``t + k`` reaches the
predictor only through the 64-d skill. ISD and predictor train jointly; the depth model stays frozen.
:func:`fsd_eval` measures whether the skill is informative (MSE with the own skill vs copy / shuffled).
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
        self.mid = _block(c3, c3, False)
        self.dec = nn.ModuleList(
            [_block(c3 + c3, c2, False), _block(c2 + c2, c1, False), _block(c1 + c1, c1, False)]
        )
        # FiLM of the bottleneck and of each decoder stage's output, zero-init (identity at the start)
        self.film = nn.ModuleList(nn.Linear(cond_dim, 2 * c) for c in (c3, c2, c1, c1))
        for film in self.film:
            nn.init.zeros_(film.weight)
            nn.init.zeros_(film.bias)
        self.out = nn.Conv2d(c1, 3, 3, padding=1)
        nn.init.zeros_(self.out.weight)  # zero residual at the start: the prediction is the copy of frame t
        nn.init.zeros_(self.out.bias)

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
        x = _modulate(self.mid(x), self.film[0](cond))
        for block, skip, film in zip(self.dec, reversed(skips), self.film[1:], strict=True):
            x = _modulate(block(torch.cat([x, skip], dim=1)), film(cond))
            x = F.interpolate(x, scale_factor=2, mode="nearest")
        return (x0 + self.out(x)).clamp(0, 1)


def _modulate(x: torch.Tensor, film: torch.Tensor) -> torch.Tensor:
    """FiLM: ``x * (1 + scale) + shift`` with ``(scale, shift)`` = the two halves of ``film`` ``(B, 2C)``."""
    scale, shift = film.chunk(2, dim=-1)
    return x * (1 + scale[..., None, None]) + shift[..., None, None]


def fsd_loss(
    isd: InverseSkillDynamics, predictor: FuturePredictor, frame_t: torch.Tensor, frame_tk: torch.Tensor
) -> torch.Tensor:
    """Pixel MSE between the predicted and the real frame ``t + k`` (scalar), through the ISD's skill token.

    The predictor sees frame ``t + k`` only through the skill: ``frame_tk`` reaches it through
    ``isd(frame_t, frame_tk)`` (64-d) and ``isd.skill_token`` alone.

    Args:
        isd: The trainable ISD (``frozen=False``).
        predictor: The future-frame predictor.
        frame_t: ``(B, 3, H, W)`` uint8.
        frame_tk: ``(B, 3, H, W)`` uint8.
    """
    skill = isd(frame_t, frame_tk)  # (B, 64)
    cond = isd.skill_token(skill)[:, 0]  # (B, out_dim)
    prediction = predictor(frame_t, cond)
    return F.mse_loss(prediction, predictor.to_unit(frame_tk))


@torch.no_grad()
def fsd_eval(
    isd: InverseSkillDynamics,
    predictor: FuturePredictor,
    frame_t: torch.Tensor,
    frame_tk: torch.Tensor,
    seed: int = 0,
) -> dict[str, float]:
    """How much the skill tells the predictor: future-frame MSE with the pair's own skill and without it.

    Args:
        isd: The ISD.
        predictor: The future-frame predictor.
        frame_t: ``(B, 3, H, W)`` uint8, ``B >= 2`` (held-out pairs, for a fair number).
        frame_tk: ``(B, 3, H, W)`` uint8.
        seed: Seed of the permutation that shuffles the skills.

    Returns:
        ``mse_skill`` (each pair's own skill), ``mse_copy`` (predict frame ``t + k`` = frame ``t``),
        ``mse_shuffled`` (the skills permuted across the pairs, no pair keeping its own) and
        ``mse_mean_skill`` (every pair gets the mean skill). A skill carries information about the frame
        change when ``mse_skill`` is clearly below the other three.
    """
    if frame_t.shape[0] < 2:
        raise ValueError("fsd_eval needs at least 2 pairs to shuffle the skills")
    was_training = isd.training, predictor.training
    isd.eval()
    predictor.eval()
    skill = isd(frame_t, frame_tk)
    perm = torch.randperm(len(skill), generator=torch.Generator().manual_seed(seed))
    derangement = torch.empty_like(perm)
    derangement[perm] = perm.roll(1)  # pair perm[i] takes the skill of pair perm[i - 1]: never its own
    target = predictor.to_unit(frame_tk)

    def mse(s: torch.Tensor) -> float:
        return float(F.mse_loss(predictor(frame_t, isd.skill_token(s)[:, 0]), target))

    out = {
        "mse_skill": mse(skill),
        "mse_copy": float(F.mse_loss(predictor.to_unit(frame_t), target)),
        "mse_shuffled": mse(skill[derangement]),
        "mse_mean_skill": mse(skill.mean(0, keepdim=True).expand_as(skill)),
    }
    isd.train(was_training[0])
    predictor.train(was_training[1])
    return out


@dataclass
class FSDHistory:
    """Per-step training record."""

    loss: list[float] = field(default_factory=list)  # FSD pixel MSE per step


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
