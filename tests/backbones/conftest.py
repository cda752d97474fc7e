"""Fixtures of the GR00T N1.5 backbone tests: tiny models, synthetic batches, output amplification."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import pytest
import torch

from backbones.gr00t_n15.action_head import CategorySpecificLinear
from backbones.gr00t_n15.config import Gr00tN15Config
from backbones.gr00t_n15.model import Gr00tN15


@dataclass
class Batch:
    images: torch.Tensor  # (B, V, 3, H, W) uint8
    instructions: list[str]
    state: torch.Tensor  # (B, S)
    actions: torch.Tensor  # (B, H, A)
    action_is_pad: torch.Tensor  # (B, H)
    embodiment_id: torch.Tensor  # (B,)
    noise: torch.Tensor  # (B, H, 32) initial sample for deterministic sample_actions


def _amplify(model: Gr00tN15) -> Gr00tN15:
    """Re-init the embodiment-specific layers with std 1/sqrt(fan_in).

    The official init (0.02 randn) makes the random expert's velocity ~1e-3, which hides how much its inputs
    matter; with unit-gain layers an input change shows up at O(1e-2..1) in the actions.
    """
    gen = torch.Generator().manual_seed(123)
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, CategorySpecificLinear):
                fan_in = module.W.shape[1]
                module.W.copy_(torch.randn(module.W.shape, generator=gen) / math.sqrt(fan_in))
    return model


@pytest.fixture
def build_tiny() -> Callable[..., Gr00tN15]:
    """``build_tiny(**config_fields)``: a seeded tiny model in eval mode (amplified unless amplify=False)."""

    def build(amplify: bool = True, seed: int = 0, **fields: object) -> Gr00tN15:
        torch.manual_seed(seed)
        model = Gr00tN15Config(size="tiny", **fields).build().eval()
        return _amplify(model) if amplify else model

    return build


@pytest.fixture
def make_batch() -> Callable[..., Batch]:
    """``make_batch(batch=2, views=2, hw=64, state_dim=7, action_dim=7, seed=0)``: random inputs."""

    def make(
        batch: int = 2, views: int = 2, hw: int = 64, state_dim: int = 7, action_dim: int = 7, seed: int = 0
    ) -> Batch:
        gen = torch.Generator().manual_seed(seed)
        texts = ["pick up the red cube", "push the button", "open the laptop lid slowly", "stack"]
        return Batch(
            images=torch.randint(0, 256, (batch, views, 3, hw, hw), dtype=torch.uint8, generator=gen),
            instructions=[texts[i % len(texts)] for i in range(batch)],
            state=torch.randn(batch, state_dim, generator=gen),
            actions=torch.randn(batch, 16, action_dim, generator=gen).clamp(-1, 1),
            action_is_pad=torch.zeros(batch, 16, dtype=torch.bool),
            embodiment_id=torch.tensor([31, 3, 31, 0][:batch] + [31] * max(0, batch - 4)),
            noise=torch.randn(batch, 16, 32, generator=gen),
        )

    return make
