"""What a method may use of the backbone it contributes to: the :class:`Backbone` protocol.

A method reads the backbone's sizes and, for a demo encoder that shares its vision tower (SigLIP per
frame), the tower; the policy calls ``encode`` / ``action_loss`` / ``sample_actions``. Nothing else of the
backbone (its submodules, its prompt builder) is part of the method API, so another backbone that offers
these is usable by every method.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

from framework.core.shard import WHOLE_BATCH, BatchShard

if TYPE_CHECKING:
    import torch
    from torch import nn

    from framework.core.hooks import BackboneOutput, HookInputs


@runtime_checkable
class Backbone(Protocol):
    """The backbone surface methods and the policy use.

    Attributes:
        hidden_size: ``D``, the VLM width: hook tokens must have it.
        image_size: Square input resolution of the vision tower, pixels.
        action_horizon: ``H``, actions per chunk.
    """

    hidden_size: int
    image_size: int

    @property
    def action_horizon(self) -> int:
        """``H``, actions per chunk."""

    def vision_tower(self) -> nn.Module:
        """The VLM's vision tower (a module mapping ``(N, 3, s, s)`` pixels to patch features)."""

    def encode(
        self,
        images: torch.Tensor,
        instructions: list[str],
        hooks: HookInputs | None = None,
        image_mask: torch.Tensor | None = None,
    ) -> BackboneOutput:
        """One VLM pass over ``(B, V, 3, H, W)`` uint8 images, ``B`` instructions and the hook tokens."""

    def action_loss(
        self,
        vl: BackboneOutput,
        state: torch.Tensor,
        actions: torch.Tensor,
        action_is_pad: torch.Tensor,
        embodiment_id: torch.Tensor,
        generator: torch.Generator | None = None,
        shard: BatchShard = WHOLE_BATCH,
    ) -> torch.Tensor:
        """Flow-matching loss of ``(B, H, A)`` normalized action chunks given the VLM pass.

        ``shard`` is this process's part of the global batch: random draws and mean denominators are taken
        over the global batch (:mod:`framework.core.shard`), so splitting it over processes changes nothing.
        """

    def sample_actions(
        self,
        vl: BackboneOutput,
        state: torch.Tensor,
        embodiment_id: torch.Tensor,
        action_dim: int,
        num_steps: int | None = None,
        generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``(B, H, action_dim)`` normalized action chunks sampled given the VLM pass."""
