"""Dimension presets of the GR00T N1.5 re-implementation (``tiny``, ``small``, ``medium``, ``n1.5``).

A preset fixes every width, depth and count of the three parts (vision tower, truncated LLM, action head).
``n1.5`` reproduces the official checkpoint (``nvidia/GR00T-N1.5-3B``); ``tiny`` is for unit tests,
``small`` is the CPU default of the embedded benchmark and ``medium`` a larger size a CPU can still train
(the second size of ``dcvla bench peer``). Config fields may override a few entries
(``select_layer``, ``dropout``, ``mlp_connector_layers``), see :func:`resolve_dims`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from backbones.gr00t_n15.config import Gr00tN15Config


@dataclass(frozen=True)
class Gr00tN15Dims:
    """Every architecture number of one size preset.

    Vision tower (SigLIP), connector and LLM (Qwen3):

    Attributes:
        vision_hidden: SigLIP width ``C_vit``.
        vision_intermediate: SigLIP MLP width.
        vision_layers: SigLIP encoder layers.
        vision_heads: SigLIP attention heads.
        image_size: Square input resolution of the vision tower.
        patch_size: SigLIP patch size.
        use_pixel_shuffle: Pixel shuffle (space-to-depth, ratio ``downsample_ratio``) before ``mlp1``.
        downsample_ratio: Pixel-shuffle ratio (0.5: 2x2 patches become one token of width ``4 C_vit``).
        mlp_connector_layers: ``mlp1`` form: 1 (Linear) or 2 (LayerNorm, Linear, GELU, Linear).
        llm_hidden: Qwen3 width ``D`` (the width of phi, psi, z and of hook tokens).
        llm_intermediate: Qwen3 MLP width.
        llm_layers: Qwen3 decoder layers kept (the official ``select_layer``).
        llm_heads: Qwen3 query heads.
        llm_kv_heads: Qwen3 key/value heads (grouped-query attention).
        llm_head_dim: Qwen3 head dimension.
        vocab_size: Qwen3 embedding rows.
        rope_theta: RoPE base.
        rms_norm_eps: Qwen3 RMSNorm epsilon.
        max_position_embeddings: Qwen3 RoPE table length.

    Action head:

    Attributes:
        input_embedding_dim: Width of the state/future/action tokens (= DiT inner width).
        action_hidden_size: Hidden width of the state encoder / action decoder (= DiT ``output_dim``).
        dit_layers: DiT blocks (even blocks cross-attend, odd blocks self-attend).
        dit_heads: DiT attention heads.
        dit_head_dim: DiT head dimension (``dit_heads * dit_head_dim == input_embedding_dim``).
        vl_layers: Blocks of the VL self-attention transformer applied to the VLM tokens.
        vl_heads: Its heads.
        vl_head_dim: Its head dimension (``vl_heads * vl_head_dim == llm_hidden``).
        num_future_tokens: Learnable future tokens between the state token and the action tokens.
        max_seq_len: Rows of the action position embedding.
        max_num_embodiments: Embodiment-specific projector slots.
        dropout: Dropout of the DiT and VL self-attention (attention output, FF and final dropout).
        projector_init_std: Init std of the embodiment-specific projector weights (state encoder, action
            encoder, action decoder). The official 0.02 suits N1.5's widths (and is overwritten by its
            weights); at the small widths of ``tiny``/``small`` it shrinks the action path's signal by
            ~60x, and from-scratch training stalls for ~100 steps, so those use fan-in scaling (None:
            ``1 / sqrt(fan_in)``).
    """

    vision_hidden: int
    vision_intermediate: int
    vision_layers: int
    vision_heads: int
    image_size: int
    patch_size: int
    use_pixel_shuffle: bool
    downsample_ratio: float
    mlp_connector_layers: int
    llm_hidden: int
    llm_intermediate: int
    llm_layers: int
    llm_heads: int
    llm_kv_heads: int
    llm_head_dim: int
    vocab_size: int
    rope_theta: float
    rms_norm_eps: float
    max_position_embeddings: int
    input_embedding_dim: int
    action_hidden_size: int
    dit_layers: int
    dit_heads: int
    dit_head_dim: int
    vl_layers: int
    vl_heads: int
    vl_head_dim: int
    num_future_tokens: int
    max_seq_len: int = 1024
    max_num_embodiments: int = 32
    dropout: float = 0.0
    projector_init_std: float | None = None

    def __post_init__(self) -> None:
        problems = []
        if self.image_size % self.patch_size:
            problems.append(f"image_size {self.image_size} is not a multiple of patch_size {self.patch_size}")
        side = self.image_size // self.patch_size
        if self.use_pixel_shuffle and (side * self.downsample_ratio) % 1:
            problems.append(f"{side}x{side} patches cannot be pixel-shuffled by {self.downsample_ratio}")
        if self.mlp_connector_layers not in (1, 2):
            problems.append(f"mlp_connector_layers must be 1 or 2, got {self.mlp_connector_layers}")
        if self.dit_heads * self.dit_head_dim != self.input_embedding_dim:
            problems.append("dit_heads * dit_head_dim must equal input_embedding_dim")
        if self.vl_heads * self.vl_head_dim != self.llm_hidden:
            problems.append("vl_heads * vl_head_dim must equal llm_hidden (the VLM width)")
        if self.llm_heads % self.llm_kv_heads:
            problems.append("llm_heads must be a multiple of llm_kv_heads")
        if self.vision_hidden % self.vision_heads:
            problems.append("vision_hidden must be a multiple of vision_heads")
        if self.llm_layers < 1:
            problems.append("llm_layers (select_layer) must be >= 1")
        if problems:
            raise ValueError("inconsistent GR00T N1.5 dimensions: " + "; ".join(problems))

    @property
    def num_patches(self) -> int:
        """Patches per view at ``image_size``."""
        return (self.image_size // self.patch_size) ** 2

    @property
    def tokens_per_image(self) -> int:
        """LLM tokens per camera view (after the optional pixel shuffle)."""
        if self.use_pixel_shuffle:
            return int(self.num_patches * self.downsample_ratio**2)
        return self.num_patches

    @property
    def connector_in_dim(self) -> int:
        """Input width of ``mlp1``."""
        if self.use_pixel_shuffle:
            return self.vision_hidden * round(1 / self.downsample_ratio) ** 2
        return self.vision_hidden


# Offline byte-level tokenizer: 256 bytes + 8 special tokens = 264, rounded up to a multiple of 64.
OFFLINE_VOCAB_SIZE = 320

PRESETS: dict[str, Gr00tN15Dims] = {
    # Unit tests: a few thousand parameters per part; 56 px / patch 14 -> 16 patches -> 4 tokens per view.
    "tiny": Gr00tN15Dims(
        vision_hidden=32,
        vision_intermediate=64,
        vision_layers=2,
        vision_heads=2,
        image_size=56,
        patch_size=14,
        use_pixel_shuffle=True,
        downsample_ratio=0.5,
        mlp_connector_layers=2,
        llm_hidden=64,
        llm_intermediate=128,
        llm_layers=2,
        llm_heads=4,
        llm_kv_heads=2,
        llm_head_dim=16,
        vocab_size=OFFLINE_VOCAB_SIZE,
        rope_theta=1_000_000.0,
        rms_norm_eps=1e-6,
        max_position_embeddings=4096,
        input_embedding_dim=64,
        action_hidden_size=64,
        dit_layers=2,
        dit_heads=4,
        dit_head_dim=16,
        vl_layers=1,
        vl_heads=4,
        vl_head_dim=16,
        num_future_tokens=4,
    ),
    # CPU default: 112 px / patch 14 -> 64 patches -> 16 tokens per view.
    "small": Gr00tN15Dims(
        vision_hidden=192,
        vision_intermediate=768,
        vision_layers=4,
        vision_heads=3,
        image_size=112,
        patch_size=14,
        use_pixel_shuffle=True,
        downsample_ratio=0.5,
        mlp_connector_layers=2,
        llm_hidden=256,
        llm_intermediate=768,
        llm_layers=4,
        llm_heads=4,
        llm_kv_heads=2,
        llm_head_dim=64,
        vocab_size=OFFLINE_VOCAB_SIZE,
        rope_theta=1_000_000.0,
        rms_norm_eps=1e-6,
        max_position_embeddings=4096,
        input_embedding_dim=256,
        action_hidden_size=256,
        dit_layers=4,
        dit_heads=4,
        dit_head_dim=64,
        vl_layers=1,
        vl_heads=4,
        vl_head_dim=64,
        num_future_tokens=32,
    ),
    # Bench size between `small` and `n1.5` that still trains on a CPU (`dcvla bench peer`): 168 px / patch
    # 14 -> 144 patches -> 36 tokens per view; every width doubled from `small`, 6 layers per part.
    "medium": Gr00tN15Dims(
        vision_hidden=384,
        vision_intermediate=1536,
        vision_layers=6,
        vision_heads=6,
        image_size=168,
        patch_size=14,
        use_pixel_shuffle=True,
        downsample_ratio=0.5,
        mlp_connector_layers=2,
        llm_hidden=512,
        llm_intermediate=1536,
        llm_layers=6,
        llm_heads=8,
        llm_kv_heads=4,
        llm_head_dim=64,
        vocab_size=OFFLINE_VOCAB_SIZE,
        rope_theta=1_000_000.0,
        rms_norm_eps=1e-6,
        max_position_embeddings=4096,
        input_embedding_dim=512,
        action_hidden_size=512,
        dit_layers=6,
        dit_heads=8,
        dit_head_dim=64,
        vl_layers=2,
        vl_heads=8,
        vl_head_dim=64,
        num_future_tokens=32,
    ),
    # Official nvidia/GR00T-N1.5-3B. Eagle 2.5 config (eagle2_hg_model/config.json of the N1.5 code):
    # SigLIP2-so400m 1152/4304/27/16 at 224 px, patch 14, use_pixel_shuffle false, mlp_connector_layers 1
    # (Linear 1152 -> 2048), so 256 tokens per view; Qwen3-1.7B (2048/6144/16 q heads/8 kv heads/head 128,
    # vocab 151680 incl. Eagle's added tokens) cut to select_layer = 12 layers.
    "n1.5": Gr00tN15Dims(
        vision_hidden=1152,
        vision_intermediate=4304,
        vision_layers=27,
        vision_heads=16,
        image_size=224,
        patch_size=14,
        use_pixel_shuffle=False,
        downsample_ratio=0.5,
        mlp_connector_layers=1,
        llm_hidden=2048,
        llm_intermediate=6144,
        llm_layers=12,
        llm_heads=16,
        llm_kv_heads=8,
        llm_head_dim=128,
        vocab_size=151_680,
        rope_theta=1_000_000.0,
        rms_norm_eps=1e-6,
        max_position_embeddings=40_960,
        input_embedding_dim=1536,
        action_hidden_size=1024,
        dit_layers=16,
        dit_heads=32,
        dit_head_dim=48,
        vl_layers=4,
        vl_heads=32,
        vl_head_dim=64,
        num_future_tokens=32,
        dropout=0.2,
        projector_init_std=0.02,
    ),
}


def resolve_dims(config: Gr00tN15Config) -> Gr00tN15Dims:
    """The preset of ``config.size`` with the config's overrides applied.

    Args:
        config: The backbone config (``size``, ``select_layer``, ``dropout``, ``mlp_connector_layers``,
            ``use_pixel_shuffle``).

    Returns:
        The resolved, validated dimensions.
    """
    overrides: dict[str, object] = {}
    if config.select_layer is not None:
        overrides["llm_layers"] = config.select_layer
    if config.dropout is not None:
        overrides["dropout"] = config.dropout
    if config.mlp_connector_layers is not None:
        overrides["mlp_connector_layers"] = config.mlp_connector_layers
    if config.use_pixel_shuffle is not None:
        overrides["use_pixel_shuffle"] = config.use_pixel_shuffle
    return dataclasses.replace(PRESETS[config.size], **overrides)
