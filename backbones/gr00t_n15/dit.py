"""Transformer blocks of the action expert: the DiT and the VL self-attention transformer.

Re-implemented with ``torch.nn.functional.scaled_dot_product_attention``; parameter names follow the
official diffusers-based modules (``attn1.to_q/to_k/to_v/to_out.0``, ``ff.net.0.proj``, ``ff.net.2``,
``norm1.linear``, ``timestep_encoder.timestep_embedder.linear_1/2``, ``proj_out_1/2``) so that the
official state dict loads unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from backbones.attention import scaled_dot_product_attention

KeyValue = tuple[torch.Tensor, torch.Tensor]  # an attention's keys and values, each (B, heads, S, head_dim)


def timestep_embedding(timesteps: torch.Tensor, dim: int = 256) -> torch.Tensor:
    """Sinusoidal timestep features (diffusers ``Timesteps(dim, flip_sin_to_cos=True, shift=1)``).

    Args:
        timesteps: ``(B,)`` discrete timesteps (any numeric dtype).
        dim: Feature width (even).

    Returns:
        ``(B, dim)`` float32 ``[cos, sin]`` features with frequencies ``exp(-ln(1e4) i / (dim/2 - 1))``.
    """
    half = dim // 2
    exponent = -math.log(10000.0) * torch.arange(half, dtype=torch.float32, device=timesteps.device)
    freqs = torch.exp(exponent / (half - 1))
    args = timesteps.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


class TimestepEmbedder(nn.Module):
    """``linear_1`` -> SiLU -> ``linear_2`` (diffusers ``TimestepEmbedding``)."""

    def __init__(self, in_channels: int, dim: int) -> None:
        super().__init__()
        self.linear_1 = nn.Linear(in_channels, dim)
        self.linear_2 = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, in_channels) -> (B, dim)``."""
        return self.linear_2(F.silu(self.linear_1(x)))


class TimestepEncoder(nn.Module):
    """Discrete timestep -> conditioning vector ``temb`` ``(B, dim)``."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.timestep_embedder = TimestepEmbedder(256, dim)

    def forward(self, timesteps: torch.Tensor) -> torch.Tensor:
        """``(B,)`` timesteps -> ``(B, dim)``."""
        features = timestep_embedding(timesteps, 256).to(self.timestep_embedder.linear_1.weight.dtype)
        return self.timestep_embedder(features)


class AdaLayerNorm(nn.Module):
    """``LayerNorm(x) * (1 + scale) + shift`` with ``(scale, shift) = linear(SiLU(temb))``."""

    def __init__(self, dim: int, eps: float = 1e-5) -> None:
        super().__init__()
        self.linear = nn.Linear(dim, 2 * dim)
        self.norm = nn.LayerNorm(dim, eps=eps, elementwise_affine=False)

    def forward(self, x: torch.Tensor, temb: torch.Tensor) -> torch.Tensor:
        """``x`` ``(B, T, dim)``, ``temb`` ``(B, dim)`` -> ``(B, T, dim)``."""
        scale, shift = self.linear(F.silu(temb)).chunk(2, dim=1)
        return self.norm(x) * (1 + scale[:, None]) + shift[:, None]


class Attention(nn.Module):
    """Multi-head (cross-)attention with diffusers' parameter names.

    Args:
        query_dim: Width of the queries and of the output.
        heads: Number of heads.
        head_dim: Width per head.
        cross_attention_dim: Width of the keys/values source (None: self-attention).
        dropout: Dropout after the output projection (``to_out.1``).
        bias: Bias of the q/k/v projections.
    """

    def __init__(
        self,
        query_dim: int,
        heads: int,
        head_dim: int,
        cross_attention_dim: int | None = None,
        dropout: float = 0.0,
        bias: bool = True,
    ) -> None:
        super().__init__()
        inner = heads * head_dim
        source = cross_attention_dim or query_dim
        self.heads = heads
        self.is_cross_attention = cross_attention_dim is not None
        self.to_q = nn.Linear(query_dim, inner, bias=bias)
        self.to_k = nn.Linear(source, inner, bias=bias)
        self.to_v = nn.Linear(source, inner, bias=bias)
        self.to_out = nn.ModuleList([nn.Linear(inner, query_dim), nn.Dropout(dropout)])

    def project_kv(self, source: torch.Tensor) -> KeyValue:
        """Keys and values of ``source`` ``(B, S, C)``, split into heads: two ``(B, heads, S, head_dim)``."""
        b, s, _ = source.shape
        k = self.to_k(source).view(b, s, self.heads, -1).transpose(1, 2)
        v = self.to_v(source).view(b, s, self.heads, -1).transpose(1, 2)
        return k, v

    def forward(
        self,
        x: torch.Tensor,
        context: torch.Tensor | None = None,
        key_mask: torch.Tensor | None = None,
        kv: KeyValue | None = None,
    ) -> torch.Tensor:
        """Attend from ``x`` to ``context`` (or to ``x``).

        Args:
            x: ``(B, T, query_dim)`` queries.
            context: ``(B, S, cross_attention_dim)`` keys/values source, or None for self-attention.
            key_mask: ``(B, S)`` bool, True for keys that may be attended (None: all).
            kv: :meth:`project_kv` of ``context`` computed before (``context`` is then not read): the
                denoising steps of one chunk share their VL tokens, so they project them once.

        Returns:
            ``(B, T, query_dim)``.
        """
        b, t, _ = x.shape
        q = self.to_q(x).view(b, t, self.heads, -1).transpose(1, 2)
        k, v = kv if kv is not None else self.project_kv(x if context is None else context)
        mask = None if key_mask is None else key_mask[:, None, None, :]
        out = scaled_dot_product_attention(q, k, v, attn_mask=mask)
        out = out.transpose(1, 2).reshape(b, t, -1)
        return self.to_out[1](self.to_out[0](out))


class GeluProjection(nn.Module):
    """``GELU(tanh)(proj(x))`` (diffusers ``GELU(approximate="tanh")``, key ``proj``)."""

    def __init__(self, dim: int, inner: int) -> None:
        super().__init__()
        self.proj = nn.Linear(dim, inner)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., dim) -> (..., inner)``."""
        return F.gelu(self.proj(x), approximate="tanh")


class FeedForward(nn.Module):
    """``net``: GeluProjection(dim -> 4 dim), Dropout, Linear(4 dim -> dim)[, Dropout]."""

    def __init__(self, dim: int, dropout: float = 0.0, final_dropout: bool = True) -> None:
        super().__init__()
        layers: list[nn.Module] = [GeluProjection(dim, 4 * dim), nn.Dropout(dropout), nn.Linear(4 * dim, dim)]
        if final_dropout:
            layers.append(nn.Dropout(dropout))
        self.net = nn.ModuleList(layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., dim) -> (..., dim)``."""
        for layer in self.net:
            x = layer(x)
        return x


class BasicTransformerBlock(nn.Module):
    """Pre-norm block: (Ada)LayerNorm -> (cross-)attention -> residual; LayerNorm -> FF -> residual.

    Each block does either self- or cross-attention (``attn1``), never both.

    Args:
        dim: Token width.
        heads: Attention heads.
        head_dim: Width per head.
        cross_attention_dim: Context width for a cross-attention block (None: self-attention).
        dropout: Dropout rate (attention output, FF, final dropout).
        ada_norm: AdaLayerNorm conditioned on ``temb`` (DiT) instead of an affine LayerNorm.
        norm_affine: Learnable affine ``norm3`` (and ``norm1`` when not AdaLN).
    """

    def __init__(
        self,
        dim: int,
        heads: int,
        head_dim: int,
        cross_attention_dim: int | None = None,
        dropout: float = 0.0,
        ada_norm: bool = False,
        norm_affine: bool = True,
    ) -> None:
        super().__init__()
        self.ada_norm = ada_norm
        self.norm1: nn.Module = (
            AdaLayerNorm(dim) if ada_norm else nn.LayerNorm(dim, eps=1e-5, elementwise_affine=norm_affine)
        )
        self.attn1 = Attention(dim, heads, head_dim, cross_attention_dim, dropout=dropout)
        self.norm3 = nn.LayerNorm(dim, eps=1e-5, elementwise_affine=norm_affine)
        self.ff = FeedForward(dim, dropout=dropout, final_dropout=True)
        self.final_dropout = nn.Dropout(dropout)

    def forward(
        self,
        x: torch.Tensor,
        context: torch.Tensor | None = None,
        context_mask: torch.Tensor | None = None,
        temb: torch.Tensor | None = None,
        kv: KeyValue | None = None,
    ) -> torch.Tensor:
        """``x`` ``(B, T, dim)``, ``context`` ``(B, S, C)``, mask ``(B, S)`` -> ``(B, T, dim)``.

        ``kv``: ``attn1.project_kv(context)`` computed before (:meth:`Attention.forward`).
        """
        h = self.norm1(x, temb) if self.ada_norm else self.norm1(x)
        x = x + self.final_dropout(self.attn1(h, context, context_mask, kv=kv))
        return x + self.ff(self.norm3(x))


class DiT(nn.Module):
    """Diffusion transformer over ``[state, future, action]`` tokens, AdaLN-conditioned on the timestep.

    Even blocks cross-attend to the VL tokens, odd blocks self-attend (``interleave_self_attention``).

    Args:
        heads: Attention heads.
        head_dim: Width per head (inner width ``heads * head_dim``).
        output_dim: Output width (``proj_out_2``).
        num_layers: Blocks.
        cross_attention_dim: Width of the VL tokens.
        dropout: Dropout rate.
    """

    def __init__(
        self,
        heads: int,
        head_dim: int,
        output_dim: int,
        num_layers: int,
        cross_attention_dim: int,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        inner = heads * head_dim
        self.timestep_encoder = TimestepEncoder(inner)
        self.transformer_blocks = nn.ModuleList(
            BasicTransformerBlock(
                inner,
                heads,
                head_dim,
                cross_attention_dim=None if index % 2 == 1 else cross_attention_dim,
                dropout=dropout,
                ada_norm=True,
                norm_affine=False,
            )
            for index in range(num_layers)
        )
        self.norm_out = nn.LayerNorm(inner, eps=1e-6, elementwise_affine=False)
        self.proj_out_1 = nn.Linear(inner, 2 * inner)
        self.proj_out_2 = nn.Linear(inner, output_dim)

    def project_context(self, encoder_hidden_states: torch.Tensor) -> list[KeyValue]:
        """Every cross-attention block's keys and values of the VL tokens ``(B, S, cross_attention_dim)``.

        They do not depend on the noisy actions or the timestep, so the Euler steps of one action chunk
        share them (``forward(..., context_kv=...)``): the result is the same, with the VL tokens
        projected once per chunk instead of once per step.
        """
        return [
            block.attn1.project_kv(encoder_hidden_states)
            for block in self.transformer_blocks
            if block.attn1.is_cross_attention
        ]

    def forward(
        self,
        hidden_states: torch.Tensor,
        encoder_hidden_states: torch.Tensor,
        timestep: torch.Tensor,
        encoder_attention_mask: torch.Tensor | None = None,
        context_kv: Sequence[KeyValue] | None = None,
    ) -> torch.Tensor:
        """Denoiser body.

        Args:
            hidden_states: ``(B, T, inner)`` state/future/action tokens.
            encoder_hidden_states: ``(B, S, cross_attention_dim)`` VL tokens.
            timestep: ``(B,)`` long discrete timesteps.
            encoder_attention_mask: ``(B, S)`` bool (True: real) or None (attend to all, as official).
            context_kv: :meth:`project_context` of ``encoder_hidden_states`` computed before (the Euler
                steps of one chunk), else each cross-attention block projects the VL tokens itself.

        Returns:
            ``(B, T, output_dim)``.
        """
        temb = self.timestep_encoder(timestep)
        x = hidden_states
        projected = iter(context_kv) if context_kv is not None else None
        for block in self.transformer_blocks:
            if block.attn1.is_cross_attention:
                kv = next(projected) if projected is not None else None
                x = block(x, encoder_hidden_states, encoder_attention_mask, temb=temb, kv=kv)
            else:
                x = block(x, temb=temb)
        shift, scale = self.proj_out_1(F.silu(temb)).chunk(2, dim=1)
        x = self.norm_out(x) * (1 + scale[:, None]) + shift[:, None]
        return self.proj_out_2(x)


class SelfAttentionTransformer(nn.Module):
    """VL self-attention applied to the (vlln-normed) VLM tokens before the DiT.

    Args:
        heads: Attention heads.
        head_dim: Width per head (``heads * head_dim`` = VLM width).
        num_layers: Blocks.
        dropout: Dropout rate.
    """

    def __init__(self, heads: int, head_dim: int, num_layers: int, dropout: float = 0.0) -> None:
        super().__init__()
        self.transformer_blocks = nn.ModuleList(
            BasicTransformerBlock(heads * head_dim, heads, head_dim, dropout=dropout)
            for _ in range(num_layers)
        )

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """``x`` ``(B, S, D)``, ``mask`` ``(B, S)`` bool key mask (None: attend to all) -> ``(B, S, D)``."""
        for block in self.transformer_blocks:
            x = block(x, None, mask) if mask is not None else block(x)
        return x
