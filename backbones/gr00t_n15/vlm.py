"""The Eagle 2.5 VLM of GR00T N1.5: SigLIP tower, ``mlp1`` connector, Qwen3 truncated to ``select_layer``.

Module names follow the official model so that state-dict keys match
(``backbone.eagle_model.vision_model.vision_model.*``, ``backbone.eagle_model.mlp1.*``,
``backbone.eagle_model.language_model.model.*``). The LLM is a bare ``Qwen3Model`` under a
``language_model`` wrapper: the official ``Qwen3ForCausalLM``'s ``lm_head`` is never used by GR00T and is
not built.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from transformers import Qwen3Config, Qwen3Model, SiglipVisionConfig, SiglipVisionModel

from backbones.attention import transformers_attention
from backbones.gr00t_n15.dims import Gr00tN15Dims


def pixel_shuffle(x: torch.Tensor, ratio: float) -> torch.Tensor:
    """Space-to-depth as in Eagle: ``(N, h, w, C) -> (N, h*r, w*r, C/r^2)``.

    The channel order of each merged token is the official one (Eagle's two view/permute steps), so that
    ``mlp1`` weights transfer.

    Args:
        x: ``(N, h, w, C)`` patch features on their grid.
        ratio: Downsample ratio ``r`` (0.5 merges 2x2 patches).

    Returns:
        ``(N, h*r, w*r, C/r^2)``.
    """
    n, h, w, c = x.shape
    x = x.reshape(n, h, int(w * ratio), int(c / ratio)).transpose(1, 2)
    x = x.reshape(n, int(w * ratio), int(h * ratio), int(c / (ratio * ratio)))
    return x.transpose(1, 2).contiguous()


def build_connector(dims: Gr00tN15Dims) -> nn.Sequential:
    """``mlp1``: Linear (1-layer form) or LayerNorm, Linear, GELU, Linear (2-layer form)."""
    if dims.mlp_connector_layers == 1:
        return nn.Sequential(nn.Linear(dims.connector_in_dim, dims.llm_hidden))
    return nn.Sequential(
        nn.LayerNorm(dims.connector_in_dim),
        nn.Linear(dims.connector_in_dim, dims.llm_hidden),
        nn.GELU(),
        nn.Linear(dims.llm_hidden, dims.llm_hidden),
    )


class LanguageModel(nn.Module):
    """Holder of the truncated Qwen3 as ``.model`` (key prefix ``language_model.model.``).

    Args:
        config: The Qwen3 config (``num_hidden_layers`` = layers kept).
    """

    def __init__(self, config: Qwen3Config) -> None:
        super().__init__()
        self.model = Qwen3Model(config)

    def get_input_embeddings(self) -> nn.Embedding:
        """The token embedding table ``(vocab, D)``."""
        return self.model.embed_tokens

    def forward(
        self, inputs_embeds: torch.Tensor, attention_mask: torch.Tensor, position_ids: torch.Tensor
    ) -> torch.Tensor:
        """Run the kept layers and the final RMSNorm (= the official ``hidden_states[select_layer]``).

        Args:
            inputs_embeds: ``(B, L, D)``.
            attention_mask: ``(B, 1, L, L)`` bool (True: may attend) or additive float mask.
            position_ids: ``(B, L)`` long.

        Returns:
            ``(B, L, D)`` final hidden states.
        """
        out = self.model(
            inputs_embeds=inputs_embeds,
            attention_mask=attention_mask,
            position_ids=position_ids,
            use_cache=False,
        )
        return out.last_hidden_state


class EagleModel(nn.Module):
    """``eagle_model``: vision tower, connector and language model.

    Args:
        dims: Resolved dimensions.
        attn_implementation: transformers attention implementation ("sdpa" or "eager").
    """

    def __init__(self, dims: Gr00tN15Dims, attn_implementation: str = "sdpa") -> None:
        super().__init__()
        self.dims = dims
        self.attn_implementation = attn_implementation
        vision_config = SiglipVisionConfig(
            hidden_size=dims.vision_hidden,
            intermediate_size=dims.vision_intermediate,
            num_hidden_layers=dims.vision_layers,
            num_attention_heads=dims.vision_heads,
            image_size=dims.image_size,
            patch_size=dims.patch_size,
            num_channels=3,
            hidden_act="gelu_pytorch_tanh",
            layer_norm_eps=1e-6,
            attention_dropout=0.0,
            vision_use_head=False,
            attn_implementation=transformers_attention(attn_implementation),
        )
        text_config = Qwen3Config(
            vocab_size=dims.vocab_size,
            hidden_size=dims.llm_hidden,
            intermediate_size=dims.llm_intermediate,
            num_hidden_layers=dims.llm_layers,
            num_attention_heads=dims.llm_heads,
            num_key_value_heads=dims.llm_kv_heads,
            head_dim=dims.llm_head_dim,
            hidden_act="silu",
            max_position_embeddings=dims.max_position_embeddings,
            rms_norm_eps=dims.rms_norm_eps,
            rope_theta=dims.rope_theta,
            attention_bias=False,
            attention_dropout=0.0,
            tie_word_embeddings=False,
            use_cache=False,
            use_sliding_window=False,
            max_window_layers=dims.llm_layers,
            attn_implementation=transformers_attention(attn_implementation),
        )
        self.vision_model = SiglipVisionModel(vision_config)
        self.mlp1 = build_connector(dims)
        self.language_model = LanguageModel(text_config)

    def extract_feature(self, pixel_values: torch.Tensor) -> torch.Tensor:
        """Image tokens of each view.

        Args:
            pixel_values: ``(N, 3, S, S)`` normalized images at ``image_size``.

        Returns:
            ``(N, tokens_per_image, D)``.
        """
        features = self.vision_model(pixel_values=pixel_values).last_hidden_state
        if self.dims.use_pixel_shuffle:
            side = int(features.shape[1] ** 0.5)
            grid = features.reshape(features.shape[0], side, side, -1)
            grid = pixel_shuffle(grid, self.dims.downsample_ratio)
            features = grid.reshape(grid.shape[0], -1, grid.shape[-1])
        return self.mlp1(features)

    def attention_mask_4d(self, mask: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        """Causal + padding mask where every query may also see itself.

        Real queries never see padding keys; a padding query sees only itself, so no row is fully
        masked (no NaN anywhere, in the forward or the backward pass).

        Args:
            mask: ``(B, L)`` bool, True for real tokens.
            dtype: Dtype of an additive mask (eager attention).

        Returns:
            ``(B, 1, L, L)``: bool (sdpa: True may attend) or additive float (eager: 0 or dtype min).
        """
        length = mask.shape[1]
        causal = torch.ones(length, length, dtype=torch.bool, device=mask.device).tril()
        eye = torch.eye(length, dtype=torch.bool, device=mask.device)
        allowed = (causal[None] & mask[:, None, :]) | eye[None]
        allowed = allowed[:, None]
        if self.attn_implementation == "sdpa":
            return allowed
        additive = torch.zeros(allowed.shape, dtype=dtype, device=mask.device)
        return additive.masked_fill(~allowed, torch.finfo(dtype).min)

    def run_llm(self, inputs_embeds: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """One pass of the truncated LLM over a (possibly padded anywhere) sequence.

        Positions are ``cumsum(mask) - 1``: padding does not shift the positions of real tokens. With left
        padding only this equals the official positions up to a per-row constant offset, which RoPE (a
        relative encoding) ignores.

        Args:
            inputs_embeds: ``(B, L, D)``.
            mask: ``(B, L)`` bool, True for real tokens.

        Returns:
            ``(B, L, D)`` final states, exactly zero at padding positions.
        """
        position_ids = (mask.long().cumsum(dim=1) - 1).clamp(min=0)
        attention = self.attention_mask_4d(mask, inputs_embeds.dtype)
        hidden = self.language_model(inputs_embeds, attention, position_ids)
        return hidden * mask[..., None].to(hidden.dtype)


class EagleBackbone(nn.Module):
    """``backbone``: the Eagle model and ``eagle_linear`` (Identity: N1.5 sets ``project_to_dim: null``).

    Args:
        dims: Resolved dimensions.
        attn_implementation: transformers attention implementation.
    """

    def __init__(self, dims: Gr00tN15Dims, attn_implementation: str = "sdpa") -> None:
        super().__init__()
        self.eagle_model = EagleModel(dims, attn_implementation)
        self.eagle_linear = nn.Identity()


def preprocess_images(images: torch.Tensor, image_size: int, dtype: torch.dtype) -> torch.Tensor:
    """uint8 camera images to SigLIP input, as the official Eagle 2.5 image processor makes them.

    The official processor (GR00T N1.5 ``Eagle2_5_VLImageProcessorFast`` with one tile per image, as
    lerobot's collate asks) resizes the uint8 image with torchvision's bicubic, antialiased resize, which
    computes in float and rounds back to uint8; then ``x / 255``, mean = std = 0.5. An image already at
    ``(S, S)`` is not resized.

    Args:
        images: ``(N, 3, H, W)`` uint8 (or float in [0, 255]).
        image_size: Target square size ``S``.
        dtype: Output dtype.

    Returns:
        ``(N, 3, S, S)`` normalized with mean = std = 0.5 (values in [-1, 1]).
    """
    x = images.to(torch.float32)
    if x.shape[-2:] != (image_size, image_size):
        x = F.interpolate(
            x, size=(image_size, image_size), mode="bicubic", align_corners=False, antialias=True
        )
        x = x.clamp(0.0, 255.0).round()  # back to uint8 levels, as the official resize returns uint8
    return ((x / 255.0 - 0.5) / 0.5).to(dtype)
