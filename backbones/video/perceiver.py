"""Perceiver Resampler (Flamingo-style): a few learned latents summarize thousands of encoder tokens.

Each layer: the latents attend to ``concat(media, latents)`` (Flamingo's change to the Perceiver), with
separate LayerNorms for media and latents and bias-free q / kv / out projections; then a GELU
feed-forward. Both are residual. A final LayerNorm and a projection to the VLM width follow. The latents
are the only queries, so a layer costs ``O(L * N)`` attention and ``O(N * width)`` projections for ``N``
input tokens and ``L`` latents (N = 8,192, L = 32 at full scale).
"""

from __future__ import annotations

import torch
from torch import nn

from backbones.attention import scaled_dot_product_attention


class FeedForward(nn.Sequential):
    """LayerNorm, Linear (no bias), GELU, Linear (no bias).

    Args:
        width: Residual width.
        mult: Hidden width multiplier.
    """

    def __init__(self, width: int, mult: int) -> None:
        super().__init__(
            nn.LayerNorm(width),
            nn.Linear(width, width * mult, bias=False),
            nn.GELU(),
            nn.Linear(width * mult, width, bias=False),
        )


class PerceiverAttention(nn.Module):
    """Latents attend to the media tokens and to themselves.

    Args:
        width: Residual width.
        heads: Attention heads.
        head_dim: Width per head.
    """

    def __init__(self, width: int, heads: int, head_dim: int) -> None:
        super().__init__()
        self.heads, self.head_dim = heads, head_dim
        inner = heads * head_dim
        self.norm_media = nn.LayerNorm(width)
        self.norm_latents = nn.LayerNorm(width)
        self.to_q = nn.Linear(width, inner, bias=False)
        self.to_kv = nn.Linear(width, 2 * inner, bias=False)
        self.to_out = nn.Linear(inner, width, bias=False)

    def forward(
        self, media: torch.Tensor, latents: torch.Tensor, key_mask: torch.Tensor | None
    ) -> torch.Tensor:
        """One attention update (without the residual).

        Args:
            media: ``(B, N, W)`` input tokens.
            latents: ``(B, L, W)``.
            key_mask: ``(B, 1, 1, N + L)`` bool (True: may attend) or None.

        Returns:
            ``(B, L, W)``.
        """
        batch, num_latents = latents.shape[:2]
        latents = self.norm_latents(latents)
        keys = torch.cat([self.norm_media(media), latents], dim=1)
        q = self.to_q(latents).view(batch, num_latents, self.heads, self.head_dim).transpose(1, 2)
        k, v = self.to_kv(keys).view(batch, -1, 2, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
        out = scaled_dot_product_attention(q, k, v, attn_mask=key_mask)
        return self.to_out(out.transpose(1, 2).reshape(batch, num_latents, -1))


class PerceiverResampler(nn.Module):
    """Compress ``N`` tokens of width ``in_dim`` into ``num_latents`` tokens of width ``out_dim``.

    Args:
        in_dim: Width of the input tokens (the encoder's ``out_dim``).
        out_dim: Width of the output tokens (the VLM hidden size).
        num_latents: Output tokens ``L`` (32 video tokens in SeeTraceAct).
        depth: Attention + feed-forward layers (default 2, Vid2Robot's "2 Perceiver Resampler layers").
        width: Internal width (None: ``in_dim``, so there is no input projection; see the README).
        heads: Attention heads.
        head_dim: Width per head.
        ff_mult: Feed-forward hidden width multiplier.
        max_tokens: Largest ``N``: size of the learned positional embedding over input tokens.
    """

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        num_latents: int = 32,
        depth: int = 2,
        width: int | None = None,
        heads: int = 8,
        head_dim: int = 64,
        ff_mult: int = 4,
        max_tokens: int = 8192,
    ) -> None:
        super().__init__()
        if min(in_dim, out_dim, num_latents, depth, heads, head_dim, ff_mult, max_tokens) < 1:
            raise ValueError("every PerceiverResampler size must be >= 1")
        width = width or in_dim
        self.in_dim, self.out_dim, self.width = in_dim, out_dim, width
        self.num_latents, self.max_tokens = num_latents, max_tokens
        self.proj_in: nn.Module = nn.Identity() if width == in_dim else nn.Linear(in_dim, width)
        self.pos_embed = nn.Parameter(0.02 * torch.randn(max_tokens, width))
        self.latents = nn.Parameter(torch.randn(num_latents, width))
        self.layers = nn.ModuleList(
            nn.ModuleList([PerceiverAttention(width, heads, head_dim), FeedForward(width, ff_mult)])
            for _ in range(depth)
        )
        self.norm = nn.LayerNorm(width)
        self.proj_out = nn.Linear(width, out_dim)

    @classmethod
    def for_encoder(
        cls, encoder: nn.Module, out_dim: int, num_latents: int, depth: int, heads: int, head_dim: int
    ) -> PerceiverResampler:
        """A resampler sized for a demo encoder's output (its ``out_dim`` and ``num_tokens``).

        Args:
            encoder: A :class:`~backbones.video.encoders.DemoVideoEncoder` (``out_dim``, ``num_tokens``).
            out_dim: Width of the video tokens (the VLM width).
            num_latents: Video tokens produced.
            depth: Cross-attention blocks.
            heads: Attention heads.
            head_dim: Head width.
        """
        return cls(
            in_dim=encoder.out_dim,
            out_dim=out_dim,
            num_latents=num_latents,
            depth=depth,
            heads=heads,
            head_dim=head_dim,
            max_tokens=encoder.num_tokens,
        )

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Resample.

        Args:
            x: ``(B, N, in_dim)`` tokens, ``N <= max_tokens``, in the encoder's fixed order.
            mask: ``(B, N)`` bool, True for real tokens (None: all real). Masked tokens do not affect the
                output (they are zeroed and excluded from attention); a sample with no real token gets the
                latents' self-attention only.

        Returns:
            ``(B, num_latents, out_dim)``.
        """
        if x.ndim != 3 or x.shape[2] != self.in_dim:
            raise ValueError(f"x must be (B, N, in_dim={self.in_dim}), got {tuple(x.shape)}")
        batch, num_tokens = x.shape[:2]
        if num_tokens > self.max_tokens:
            raise ValueError(f"{num_tokens} input tokens but max_tokens is {self.max_tokens}")
        key_mask = None
        if mask is not None:
            if mask.shape != (batch, num_tokens):
                raise ValueError(f"mask must be {(batch, num_tokens)}, got {tuple(mask.shape)}")
            mask = mask.to(device=x.device, dtype=torch.bool)
            x = x.masked_fill(~mask[..., None], 0.0)
            keep = torch.ones(batch, self.num_latents, dtype=torch.bool, device=x.device)
            key_mask = torch.cat([mask, keep], dim=1)[:, None, None, :]
        media = self.proj_in(x) + self.pos_embed[:num_tokens]
        latents = self.latents.expand(batch, -1, -1)
        for attention, feed_forward in self.layers:
            latents = latents + attention(media, latents, key_mask)
            latents = latents + feed_forward(latents)
        return self.proj_out(self.norm(latents))
