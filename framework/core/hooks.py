"""The one seam between methods and the backbone.

A method never subclasses the backbone. It *contributes* through three hooks and the backbone consumes
what it returns:

1. video tokens ``(B, Nv, D)``: appended after the image+language tokens of the VLM input; their final
   hidden states are ``psi``;
2. query tokens ``(B, Nq, D)``: appended after the video tokens; their final hidden states are ``z``
   (the visual latent plan);
3. auxiliary losses: named scalars computed by the method from :class:`BackboneOutput` and the batch.

The action expert cross-attends to the whole VLM output ``[phi, psi, z]`` with its padding mask.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch


@dataclass
class HookInputs:
    """What a method adds to the VLM input sequence (all optional).

    Attributes:
        video_tokens: ``(B, Nv, D)`` embeddings appended after image+language tokens, or None.
        video_mask: ``(B, Nv)`` bool, True for real tokens; None means all real.
        query_tokens: ``(B, Nq, D)`` embeddings appended after the video tokens, or None.
        query_mask: ``(B, Nq)`` bool, True for real tokens; None means all real.
        context: Values the method computed here and needs again in its
            :meth:`~framework.core.method.Method.auxiliary_losses` of the same step (e.g. the resampled demo
            tokens before the VLM), which receives these hook inputs. The backbone never reads it; a method
            keeps no state between its hooks.
    """

    video_tokens: torch.Tensor | None = None
    video_mask: torch.Tensor | None = None
    query_tokens: torch.Tensor | None = None
    query_mask: torch.Tensor | None = None
    context: dict[str, Any] = field(default_factory=dict)


@dataclass
class BackboneOutput:
    """The VLM pass: its token states, split by origin, and the sequence the action expert reads.

    Attributes:
        phi: ``(B, T, D)`` final states of the image+language tokens (left-padded).
        phi_mask: ``(B, T)`` bool, True for real tokens.
        psi: ``(B, Nv, D)`` final states of the video tokens (``Nv = 0`` when none were given).
        psi_mask: ``(B, Nv)`` bool.
        z: ``(B, Nq, D)`` final states of the query tokens (``Nq = 0`` when none were given).
        z_mask: ``(B, Nq)`` bool.
    """

    phi: torch.Tensor
    phi_mask: torch.Tensor
    psi: torch.Tensor
    psi_mask: torch.Tensor
    z: torch.Tensor
    z_mask: torch.Tensor

    @property
    def tokens(self) -> torch.Tensor:
        """``(B, T + Nv + Nq, D)``: ``[phi, psi, z]``, the sequence the action expert cross-attends to."""
        return torch.cat([self.phi, self.psi, self.z], dim=1)

    @property
    def mask(self) -> torch.Tensor:
        """``(B, T + Nv + Nq)`` bool padding mask of :attr:`tokens`."""
        return torch.cat([self.phi_mask, self.psi_mask, self.z_mask], dim=1)
