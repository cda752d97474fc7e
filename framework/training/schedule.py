"""Learning-rate schedule: linear warmup, then cosine decay to zero (or constant)."""

from __future__ import annotations

import math
from typing import Literal

import torch


def lr_factor(step: int, warmup_steps: int, total_steps: int, kind: Literal["cosine", "constant"]) -> float:
    """Multiplier of the peak learning rate at optimizer step ``step`` (0-based).

    Warmup rises linearly from ``1/warmup_steps`` to 1 over ``warmup_steps`` steps; cosine then decays to 0
    at ``total_steps``.
    """
    if warmup_steps > 0 and step < warmup_steps:
        return (step + 1) / warmup_steps
    if kind == "constant":
        return 1.0
    decay_steps = max(1, total_steps - warmup_steps)
    progress = min(1.0, (step - warmup_steps) / decay_steps)
    return 0.5 * (1.0 + math.cos(math.pi * progress))


def make_scheduler(
    optimizer: torch.optim.Optimizer, warmup_steps: int, total_steps: int, kind: Literal["cosine", "constant"]
) -> torch.optim.lr_scheduler.LambdaLR:
    """A ``LambdaLR`` applying :func:`lr_factor`; step it once per optimizer step."""
    return torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: lr_factor(step, warmup_steps, total_steps, kind)
    )
