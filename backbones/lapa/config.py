"""``LAQConfig``: the LAPA latent action quantizer (LAQ) network, its size preset and its weights.

Import-light (no torch at module level): experiment files validate without loading a network.
:meth:`LAQConfig.build` builds :class:`backbones.lapa.laq.LatentActionQuantizer`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

from pydantic import Field, model_validator

from framework.core.config import StrictModel

if TYPE_CHECKING:
    from backbones.lapa.laq import LatentActionQuantizer


class LAQDims(StrictModel):
    """The dimensions of one LAQ network (one entry of :data:`LAQ_PRESETS`)."""

    image_size: int = Field(ge=1)  # frames are resized to image_size x image_size
    patch_size: int = Field(ge=1)  # square patches; image_size // patch_size patches per side
    dim: int = Field(ge=1)  # transformer width
    quant_dim: int = Field(ge=1)  # width of a latent-action vector and of each codebook entry
    codebook_size: int = Field(ge=2)  # codebook entries: codes are in [0, codebook_size)
    code_seq_len: int = Field(ge=1)  # latent-action vectors per frame pair (a square number)
    spatial_depth: int = Field(ge=1)  # blocks of the encoder's spatial and of the decoder's transformer
    temporal_depth: int = Field(ge=1)  # blocks of the encoder's causal temporal transformer
    heads: int = Field(ge=1)  # attention heads
    dim_head: int = Field(ge=1)  # width of one attention head
    mlp_ratio: int = Field(4, ge=1)  # feed-forward multiplier: GEGLU width int(mlp_ratio * 2/3 * dim)

    @property
    def grid(self) -> int:
        """Patches per side of a frame."""
        return self.image_size // self.patch_size

    @property
    def ff_inner(self) -> int:
        """Hidden width of the GEGLU feed-forward (official ``int(mult * (2 / 3) * dim)``)."""
        return int(self.mlp_ratio * (2 / 3) * self.dim)

    @property
    def code_side(self) -> int:
        """Latent-action vectors per side of their square grid (``sqrt(code_seq_len)``)."""
        return math.isqrt(self.code_seq_len)

    @model_validator(mode="after")
    def _check(self) -> LAQDims:
        if self.image_size % self.patch_size:
            raise ValueError(
                f"image_size {self.image_size} is not a multiple of patch_size {self.patch_size}"
            )
        if self.code_side**2 != self.code_seq_len:
            raise ValueError(f"code_seq_len {self.code_seq_len} is not a square number")
        if self.grid % 2 or self.grid // 2 < self.code_side:
            raise ValueError(
                f"the {self.grid}x{self.grid} patch grid must be even and at least twice the "
                f"{self.code_side}x{self.code_side} code grid (one stride-2 conv, then a valid conv)"
            )
        return self


LAQ_PRESETS: dict[str, LAQDims] = {
    # unit tests: 32x32 frames, 4x4 patches of 8x8, 2x2 codes from an 8-entry codebook
    "tiny": LAQDims(
        image_size=32,
        patch_size=8,
        dim=64,
        quant_dim=16,
        codebook_size=8,
        code_seq_len=4,
        spatial_depth=1,
        temporal_depth=1,
        heads=2,
        dim_head=32,
    ),
    # the official LAPA LAQ (train_sthv2.py): 256x256 frames, 8x8 patches of 32x32, 4 codes out of 8
    "full": LAQDims(
        image_size=256,
        patch_size=32,
        dim=1024,
        quant_dim=32,
        codebook_size=8,
        code_seq_len=4,
        spatial_depth=8,
        temporal_depth=8,
        heads=16,
        dim_head=64,
    ),
}


class LAQConfig(StrictModel):
    """The LAPA latent action quantizer: which size, which weights, trainable or frozen.

    ``pretrained`` is a ``.safetensors`` file written by
    :meth:`~backbones.lapa.laq.LatentActionQuantizer.save` (this re-implementation's own layout), or an
    official LAPA LAQ checkpoint (``laq_openx.pt``, a ``torch.save`` state dict, for ``size="full"``), loaded
    strictly: every tensor must map (see ``backbones/lapa/README.md``). A frozen LAQ has no gradients and
    stays in eval mode, so its codes are deterministic and can be pre-computed as labels.
    """

    size: Literal["tiny", "full"] = "full"  # dims preset: "full" = the official LAQ, "tiny" = tests
    pretrained: str | None = None  # our safetensors file of this size, or an official .pt (None: random init)
    frozen: bool = False  # no gradients, eval mode kept (set for label extraction)
    discarding_threshold: float = Field(0.1, ge=0.0)  # a code used < threshold*num_batches times is replaced

    @property
    def dims(self) -> LAQDims:
        """The dimensions of ``size``."""
        return LAQ_PRESETS[self.size]

    def build(self) -> LatentActionQuantizer:
        """Build the network (and load ``pretrained`` if set).

        Returns:
            The LAQ network; frozen and in eval mode if ``frozen``.
        """
        from backbones.lapa.laq import LatentActionQuantizer

        return LatentActionQuantizer.from_config(self)
