"""The LAPA latent action quantizer (LAQ): a discrete latent action between two frames.

Re-implemented from the description of the official LAPA code (``backbones/lapa/README.md`` marks what is
read there and what is our choice). Two frames ``(o_t, o_{t+H})`` are cut into patch tokens; a spatial
transformer (per frame, with a continuous relative position bias) and a temporal transformer (per patch,
over the two frames; not masked, only its position convolution is causal) encode them; the blocks follow the
official phenaki-style design (cosine-similarity attention with learned q/k gains, null key/values in the
cross-attention, bias-free GEGLU feed-forwards, bias-free LayerNorms); the NSVQ quantizer projects each
frame's tokens to
``quant_dim``, downsamples the patch grid with two convolutions to ``code_seq_len`` vectors and quantizes
the **difference** (next minus first) against a small codebook; a spatial decoder whose queries are the
first frame's (detached) patch embeddings cross-attends to the quantized action and predicts the pixels of
``o_{t+H}``. Training uses NSVQ's noise substitution instead of a straight-through estimator; the only
loss is the pixel MSE.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from torch import nn

from backbones.attention import scaled_dot_product_attention
from backbones.lapa.config import LAQConfig, LAQDims
from backbones.weights import LoadReport
from framework.core.errors import InvalidInputError, warn_random_frozen

FORMAT = "dcvla-laq-v1"  # safetensors metadata "format" of files written by LatentActionQuantizer.save
NSVQ_EPS = 1e-12  # added to the noise scale (as NSVQ does) and inside the perplexity log
ATTN_SCALE = 8.0  # logit scale of the cosine-similarity attention (official ``scale = 8``)
CROSS_NULL_KV = 2  # learned null key/value pairs of the decoder's cross-attention (official default)
POS_BIAS_SLOPE = 0.1  # LeakyReLU slope of the position-bias MLP


@dataclass
class LAQOutput:
    """What :meth:`LatentActionQuantizer.forward` returns.

    Attributes:
        recon: Reconstruction of ``frame_next``, float ``(B, 3, S, S)`` in [0, 1] pixel units (unclamped).
        loss: The training loss (equal to ``recon_loss``: NSVQ needs no codebook/commitment term), scalar.
        recon_loss: Pixel MSE between ``recon`` and ``frame_next`` resized to ``S``, scalar.
        codes: Nearest codebook indices, long ``(B, L)``.
        perplexity: Codebook perplexity over the batch's ``B * L`` codes (detached), scalar.
        quant_error: Mean squared distance of the latent delta to its code (detached; logged, not a loss).
    """

    recon: torch.Tensor
    loss: torch.Tensor
    recon_loss: torch.Tensor
    codes: torch.Tensor
    perplexity: torch.Tensor
    quant_error: torch.Tensor


class BiasFreeLayerNorm(nn.Module):
    """LayerNorm with a learned gain and a fixed zero shift (a persistent buffer, as the official one has).

    Args:
        dim: Normalised width.
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(dim))
        self.register_buffer("bias", torch.zeros(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise the last axis."""
        return F.layer_norm(x, x.shape[-1:], self.weight, self.bias)


class ContinuousPositionBias(nn.Module):
    """A per-head attention bias computed by an MLP from the relative 2-D position of two patches.

    The offset ``(dy, dx)`` of query patch ``i`` from key patch ``j`` is log-scaled (``sign * log(|.| + 1)``)
    and mapped by ``2 -> dim -> dim -> heads`` Linears with LeakyReLU(0.1) between them.

    Args:
        dim: MLP width (the transformer width, as officially).
        heads: Attention heads (one bias per head).
    """

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(2, dim),
            nn.LeakyReLU(POS_BIAS_SLOPE),
            nn.Linear(dim, dim),
            nn.LeakyReLU(POS_BIAS_SLOPE),
            nn.Linear(dim, heads),
        )

    def forward(self, h: int, w: int) -> torch.Tensor:
        """Bias of an ``h x w`` grid.

        Args:
            h: Grid rows.
            w: Grid columns.

        Returns:
            Float ``(heads, h*w, h*w)``: the bias added to the attention logits.
        """
        weight = self.mlp[0].weight
        ys, xs = torch.meshgrid(
            torch.arange(h, device=weight.device), torch.arange(w, device=weight.device), indexing="ij"
        )
        pos = torch.stack([ys.flatten(), xs.flatten()], dim=-1).float()  # (N, 2): (row, column)
        rel = pos[:, None, :] - pos[None, :, :]  # (N, N, 2): query minus key
        rel = torch.sign(rel) * torch.log(rel.abs() + 1)
        return self.mlp(rel.to(weight.dtype)).permute(2, 0, 1)


class PEG(nn.Module):
    """Position-generating depthwise 3-D convolution over (time, row, column), causal in time.

    Args:
        dim: Token width (one filter per channel).
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.conv = nn.Conv3d(dim, dim, kernel_size=3, groups=dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Return the convolved tokens (the caller adds them as a residual).

        Args:
            x: Tokens ``(B, T, h, w, D)``.

        Returns:
            ``(B, T, h, w, D)``: position ``t`` sees ``t-2..t`` along the second axis only.
        """
        y = x.permute(0, 4, 1, 2, 3)  # (B, D, T, h, w)
        y = F.pad(y, (1, 1, 1, 1, 2, 0))  # columns, rows: same; time: causal
        return self.conv(y).permute(0, 2, 3, 4, 1)


class Attention(nn.Module):
    """Cosine-similarity multi-head attention (self or cross), optionally with learned null key/values.

    Queries and keys are l2-normalised per head, multiplied by learned per-channel gains (``q_scale``,
    ``k_scale``) and their dot product by a fixed ``scale``. Keys/values of self-attention are computed
    from the **un-normalised** input (only the queries pass ``norm``), as in the official forward; a
    cross-attention context passes its own ``norm_context``. ``num_null_kv`` learned key/value pairs are
    prepended to the keys (they get no position bias).

    Args:
        dim: Query width.
        heads: Heads.
        dim_head: Width of one head.
        dim_context: Context width for cross-attention (None: self-attention).
        num_null_kv: Learned null key/value pairs.
        scale: Logit scale of the cosine similarities.
    """

    def __init__(
        self,
        dim: int,
        heads: int,
        dim_head: int,
        dim_context: int | None = None,
        num_null_kv: int = 0,
        scale: float = ATTN_SCALE,
    ) -> None:
        super().__init__()
        self.heads, self.scale, self.num_null_kv = heads, scale, num_null_kv
        inner = heads * dim_head
        self.norm = BiasFreeLayerNorm(dim)
        self.norm_context = BiasFreeLayerNorm(dim_context) if dim_context is not None else None
        # (heads, 2 * n, dim_head): pair k at rows 2k (key) and 2k + 1 (value)
        self.null_kv = nn.Parameter(torch.randn(heads, 2 * num_null_kv, dim_head)) if num_null_kv else None
        self.to_q = nn.Linear(dim, inner, bias=False)
        self.to_kv = nn.Linear(dim_context or dim, 2 * inner, bias=False)
        self.q_scale = nn.Parameter(torch.ones(dim_head))
        self.k_scale = nn.Parameter(torch.ones(dim_head))
        self.to_out = nn.Linear(inner, dim, bias=False)

    def forward(
        self, x: torch.Tensor, context: torch.Tensor | None = None, bias: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Attend.

        Args:
            x: Queries ``(B, N, dim)`` (pre-norm applied here).
            context: Keys/values ``(B, M, dim_context)`` (None: self-attention over ``x``).
            bias: Additive logits bias ``(heads, N, M)`` (before the null keys are prepended).

        Returns:
            ``(B, N, dim)``.
        """
        b, n, _ = x.shape
        if context is None:
            kv_in = x
        else:
            if self.norm_context is None:
                raise ValueError("this attention has no context norm: it is a self-attention")
            kv_in = self.norm_context(context)
        q = self.to_q(self.norm(x))
        k, v = self.to_kv(kv_in).chunk(2, dim=-1)
        q, k, v = (t.reshape(b, t.shape[1], self.heads, -1).transpose(1, 2) for t in (q, k, v))
        if self.null_kv is not None:
            null = self.null_kv.unsqueeze(0).expand(b, -1, -1, -1)  # (B, heads, 2n, dim_head)
            k = torch.cat([null[:, :, 0::2], k], dim=2)
            v = torch.cat([null[:, :, 1::2], v], dim=2)
        q = F.normalize(q, dim=-1) * self.q_scale
        k = F.normalize(k, dim=-1) * self.k_scale
        mask = None
        if bias is not None:
            mask = F.pad(bias.to(q.dtype), (self.num_null_kv, 0)).unsqueeze(0)
        out = scaled_dot_product_attention(q, k, v, attn_mask=mask, scale=self.scale)
        return self.to_out(out.transpose(1, 2).reshape(b, n, -1))


class FeedForward(nn.Module):
    """Pre-norm bias-free GEGLU feed-forward: ``out(a * gelu(g))`` with ``(a, g) = in(norm(x))``.

    Args:
        dim: Token width.
        inner: Hidden width (official: ``int(mult * 2 / 3 * dim)``, :attr:`LAQDims.ff_inner`).
    """

    def __init__(self, dim: int, inner: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.proj_in = nn.Linear(dim, 2 * inner, bias=False)
        self.proj_out = nn.Linear(inner, dim, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Apply (the caller adds the residual)."""
        a, gate = self.proj_in(self.norm(x)).chunk(2, dim=-1)
        return self.proj_out(a * F.gelu(gate))


class Block(nn.Module):
    """PEG, self-attention, optional cross-attention and the feed-forward, each added as a residual.

    Args:
        dims: Network dimensions.
        cross: Add cross-attention (with :data:`CROSS_NULL_KV` null key/values) to a ``dims.dim`` context.
    """

    def __init__(self, dims: LAQDims, cross: bool = False) -> None:
        super().__init__()
        self.peg = PEG(dims.dim)
        self.attn = Attention(dims.dim, dims.heads, dims.dim_head)
        self.cross = None
        if cross:
            self.cross = Attention(dims.dim, dims.heads, dims.dim_head, dims.dim, num_null_kv=CROSS_NULL_KV)
        self.ff = FeedForward(dims.dim, dims.ff_inner)


class STTransformer(nn.Module):
    """A stack of :class:`Block` over token sequences, then a bias-free LayerNorm.

    The caller arranges the tokens of a ``(B, T, h, w)`` video into sequences: ``(B*T, h*w, D)`` to attend
    over space, ``(B*h*w, T, D)`` to attend over time (no mask: attention is not causal). Each block's PEG
    views the sequence tensor as ``(B, T, h, w, D)`` by a plain reshape, exactly as the official one does.
    For the spatial layout that is the true video; for the temporal layout it is not (the official
    temporal PEG convolves a reshuffled grid), and we reproduce that too so that official weights compute
    the same function.

    Args:
        dims: Network dimensions.
        depth: Blocks.
        cross: Blocks cross-attend to a context.
    """

    def __init__(self, dims: LAQDims, depth: int, cross: bool = False) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(Block(dims, cross) for _ in range(depth))
        self.norm_out = BiasFreeLayerNorm(dims.dim)

    def forward(
        self,
        x: torch.Tensor,
        video_shape: tuple[int, int, int, int],
        bias: torch.Tensor | None = None,
        context: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Run the blocks.

        Args:
            x: Token sequences ``(S, n, D)`` with ``S * n == B * T * h * w``.
            video_shape: ``(B, T, h, w)`` of the video the tokens come from (the PEG's view).
            bias: Self-attention logits bias ``(heads, n, n)`` (spatial position bias) or None.
            context: Cross-attention context ``(S, M, D)`` (blocks without cross-attention ignore it).

        Returns:
            ``(S, n, D)``, layer-normed.
        """
        for block in self.blocks:
            x = x + block.peg(x.reshape(*video_shape, -1)).reshape(x.shape)
            x = x + block.attn(x, bias=bias)
            if block.cross is not None and context is not None:
                x = x + block.cross(x, context=context)
            x = x + block.ff(x)
        return self.norm_out(x)


class NSVQ(nn.Module):
    """Noise-substitution vector quantizer of the latent action (the delta between two frames' tokens).

    Each frame's ``(h, w)`` grid of ``dim`` tokens is projected to ``quant_dim``, downsampled by a stride-2
    3x3 conv, a ReLU and a valid conv to a ``s x s`` grid (``s*s = code_seq_len``); the latent action is
    ``enc(next) - enc(first)``, quantized to its nearest codebook entry. In training the quantized vector is
    ``z + (|z - q| / |r| + eps) * r`` with ``r ~ N(0, I)``: the gradient reaches the encoder through ``z`` and
    the codebook through ``|z - q|``, so no codebook or commitment loss is needed.

    Args:
        dims: Network dimensions.
        discarding_threshold: :meth:`replace_unused_codes` replaces entries used fewer than
            ``threshold * num_batches`` times since the last replacement.
    """

    def __init__(self, dims: LAQDims, discarding_threshold: float = 0.1) -> None:
        super().__init__()
        self.dims = dims
        self.discarding_threshold = discarding_threshold
        q = dims.quant_dim
        self.project_in = nn.Linear(dims.dim, q)
        self.project_out = nn.Linear(q, dims.dim)
        half = dims.grid // 2
        self.downsample = nn.Sequential(
            nn.Conv2d(q, q, kernel_size=3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(q, q, kernel_size=half - dims.code_side + 1),
        )
        self.codebook = nn.Parameter(torch.randn(dims.codebook_size, q))
        self.register_buffer(
            "code_usage", torch.zeros(dims.codebook_size, dtype=torch.long), persistent=False
        )

    def _encode_frame(self, tokens: torch.Tensor) -> torch.Tensor:
        """``(B, h*w, dim)`` tokens -> ``(B, L, quant_dim)`` pre-quantization vectors (row-major grid)."""
        b = tokens.shape[0]
        g = self.dims.grid
        x = self.project_in(tokens).transpose(1, 2).reshape(b, self.dims.quant_dim, g, g)
        return self.downsample(x).flatten(2).transpose(1, 2)

    def delta(self, first: torch.Tensor, last: torch.Tensor) -> torch.Tensor:
        """The continuous latent action.

        Args:
            first: Encoder tokens of the first frame ``(B, h*w, dim)``.
            last: Encoder tokens of the next frame ``(B, h*w, dim)``.

        Returns:
            ``(B, L, quant_dim)``: ``enc(last) - enc(first)``.
        """
        return self._encode_frame(last) - self._encode_frame(first)

    def nearest(self, z: torch.Tensor) -> torch.Tensor:
        """Nearest codebook index (squared Euclidean distance) of each vector.

        Args:
            z: ``(B, L, quant_dim)``.

        Returns:
            Long ``(B, L)`` in ``[0, codebook_size)``.
        """
        dist = (
            z.pow(2).sum(-1, keepdim=True)
            - 2 * z @ self.codebook.t()
            + self.codebook.pow(2).sum(-1)[None, None, :]
        )
        return dist.argmin(-1)

    def forward(
        self, z: torch.Tensor, noise: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Quantize the latent action.

        Args:
            z: Continuous latent action ``(B, L, quant_dim)``.
            noise: Noise substitution (training); else the hard codebook vectors.

        Returns:
            ``(context (B, L, dim), codes (B, L), perplexity, quant_error)``; the last two detached scalars.
        """
        codes = self.nearest(z)
        hard = self.codebook[codes]
        if noise:
            r = torch.randn_like(z)
            residual = (z - hard).norm(dim=-1, keepdim=True)
            quantized = z + (residual / r.norm(dim=-1, keepdim=True) + NSVQ_EPS) * r
            with torch.no_grad():
                self.code_usage += torch.bincount(codes.flatten(), minlength=self.dims.codebook_size)
        else:
            quantized = hard
        with torch.no_grad():
            probs = torch.bincount(codes.flatten(), minlength=self.dims.codebook_size).float() / codes.numel()
            perplexity = torch.exp(-(probs * torch.log(probs + NSVQ_EPS)).sum())
            quant_error = (z - hard).pow(2).sum(-1).mean()
        return self.decode(quantized), codes, perplexity, quant_error

    def decode(self, quantized: torch.Tensor) -> torch.Tensor:
        """Quantized vectors ``(B, L, quant_dim)`` -> decoder context ``(B, L, dim)``, as the official decode.

        The official code views the row-major ``(B*L, quant_dim)`` vectors as ``(B, quant_dim, L)`` and
        transposes to ``(B, L, quant_dim)`` before ``project_out``: for ``L > 1`` this is not the identity
        (each context row mixes values of several codes). We reproduce that view exactly.
        """
        b, n, q = quantized.shape
        return self.project_out(quantized.reshape(b, q, n).transpose(1, 2))

    @torch.no_grad()
    def replace_unused_codes(self, num_batches: int) -> int:
        """Re-seed rarely used codebook entries from used ones (plus tiny noise) and reset the usage counts.

        Args:
            num_batches: Normaliser of the usage counts (an entry is unused if
                ``count / num_batches < discarding_threshold``).

        Returns:
            How many entries were replaced.
        """
        rate = self.code_usage.float() / num_batches
        unused = torch.nonzero(rate < self.discarding_threshold).flatten()
        used = torch.nonzero(rate >= self.discarding_threshold).flatten()
        cb = self.codebook
        if used.numel() == 0:
            cb.add_(NSVQ_EPS * torch.randn_like(cb))
        elif unused.numel() > 0:
            reps = math.ceil(unused.numel() / used.numel())
            order = torch.randperm(used.numel() * reps, device=cb.device)
            donors = used.repeat(reps)[order][: unused.numel()]
            cb[unused] = cb[donors] + NSVQ_EPS * torch.randn(unused.numel(), cb.shape[1], device=cb.device)
        self.code_usage.zero_()
        return int(unused.numel())


class LatentActionQuantizer(nn.Module):
    """LAPA's LAQ: encodes the latent action between two frames and reconstructs the second frame.

    Args:
        dims: Network dimensions (a :data:`~backbones.lapa.config.LAQ_PRESETS` entry).
        frozen: No gradients, eval mode kept.
        discarding_threshold: See :class:`NSVQ`.
    """

    def __init__(self, dims: LAQDims, frozen: bool = False, discarding_threshold: float = 0.1) -> None:
        super().__init__()
        self.dims = dims
        self.frozen = frozen
        patch_in = 3 * dims.patch_size**2
        self.patch_embed = nn.Sequential(
            nn.LayerNorm(patch_in), nn.Linear(patch_in, dims.dim), nn.LayerNorm(dims.dim)
        )
        self.pos_bias = ContinuousPositionBias(dims.dim, dims.heads)
        self.enc_spatial = STTransformer(dims, dims.spatial_depth)
        self.enc_temporal = STTransformer(dims, dims.temporal_depth)
        self.vq = NSVQ(dims, discarding_threshold)
        self.dec_spatial = STTransformer(dims, dims.spatial_depth, cross=True)
        self.to_pixels = nn.Linear(dims.dim, patch_in)
        if frozen:
            self.requires_grad_(False)
            self.eval()

    @classmethod
    def from_config(cls, config: LAQConfig) -> LatentActionQuantizer:
        """Build from a config, loading ``config.pretrained`` if set.

        Args:
            config: Size, weights, frozen.

        Returns:
            The network.

        Raises:
            InvalidInputError: The weight file is missing, of another size or has missing/mis-shaped tensors.
        """
        model = cls(config.dims, frozen=config.frozen, discarding_threshold=config.discarding_threshold)
        if config.pretrained is not None:
            model.load(config.pretrained, expected_size=config.size)
        elif config.frozen and config.size == "full":
            warn_random_frozen("LAPA LAQ (full)", "laq_pretrained")
        return model

    def train(self, mode: bool = True) -> LatentActionQuantizer:
        """Set train/eval mode; a frozen LAQ always stays in eval mode."""
        return super().train(mode and not self.frozen)

    @property
    def code_seq_len(self) -> int:
        """Codes per frame pair ``L``."""
        return self.dims.code_seq_len

    @property
    def codebook_size(self) -> int:
        """Codebook entries ``K``."""
        return self.dims.codebook_size

    # -- pixels <-> patches -------------------------------------------------------------------------------

    def preprocess(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 ``(B, 3, H, W)`` -> float ``(B, 3, S, S)`` in [0, 1] (bilinear antialiased resize if needed).

        Raises:
            InvalidInputError: Frames are not uint8 ``(B, 3, H, W)``.
        """
        if frames.dtype != torch.uint8 or frames.ndim != 4 or frames.shape[1] != 3:
            raise InvalidInputError(
                f"LAQ frames must be uint8 (B, 3, H, W), got {frames.dtype} {tuple(frames.shape)}"
            )
        dtype = self.to_pixels.weight.dtype
        x = frames.to(device=self.to_pixels.weight.device, dtype=dtype) / 255.0
        s = self.dims.image_size
        if x.shape[-2:] != (s, s):
            x = F.interpolate(x.float(), size=(s, s), mode="bilinear", antialias=True, align_corners=False)
        return x.to(dtype)

    def _patchify(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, 3, S, S)`` -> ``(B, g, g, 3*p*p)`` with channel-major patch vectors."""
        b, p, g = x.shape[0], self.dims.patch_size, self.dims.grid
        return x.reshape(b, 3, g, p, g, p).permute(0, 2, 4, 1, 3, 5).reshape(b, g, g, 3 * p * p)

    def _unpatchify(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, g, g, 3*p*p)`` -> ``(B, 3, S, S)``."""
        b, p, g = x.shape[0], self.dims.patch_size, self.dims.grid
        return x.reshape(b, g, g, 3, p, p).permute(0, 3, 1, 4, 2, 5).reshape(b, 3, g * p, g * p)

    # -- network --------------------------------------------------------------------------------------------

    def _embed_and_encode(
        self, x_t: torch.Tensor, x_next: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Patch-embed both frames and run the encoder.

        Returns:
            ``(first_emb, first, last)``: the first frame's patch embeddings ``(B, 1, g, g, D)`` and the
            encoder tokens of both frames, ``(B, g*g, D)`` each.
        """
        g = self.dims.grid
        emb = self.patch_embed(torch.stack([self._patchify(x_t), self._patchify(x_next)], dim=1))
        b, t, _, _, d = emb.shape
        shape = (b, t, g, g)
        # spatial: each frame's g*g patches
        x = self.enc_spatial(emb.reshape(b * t, g * g, d), shape, bias=self.pos_bias(g, g))
        # temporal: each patch's t frames (no mask)
        x = x.reshape(b, t, g * g, d).transpose(1, 2).reshape(b * g * g, t, d)
        x = self.enc_temporal(x, shape).reshape(b, g * g, t, d)
        return emb[:, :1], x[:, :, 0], x[:, :, 1]

    def _decode(self, first_emb: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """Next-frame pixels ``(B, 3, S, S)`` from first-frame embeddings and the action context (B, L, D)."""
        g = self.dims.grid
        b, d = first_emb.shape[0], first_emb.shape[-1]
        x = first_emb.detach().reshape(b, g * g, d)
        out = self.dec_spatial(x, (b, 1, g, g), bias=self.pos_bias(g, g), context=context)
        return self._unpatchify(self.to_pixels(out.reshape(b, g, g, d)))

    def _grad_context(self) -> torch.set_grad_enabled:
        """No gradients if frozen (else the caller's grad mode)."""
        return torch.set_grad_enabled(torch.is_grad_enabled() and not self.frozen)

    def latent_delta(self, frame_t: torch.Tensor, frame_next: torch.Tensor) -> torch.Tensor:
        """The continuous (pre-quantization) latent action.

        Args:
            frame_t: uint8 ``(B, 3, H, W)``.
            frame_next: uint8 ``(B, 3, H, W)``.

        Returns:
            Float ``(B, L, quant_dim)``.
        """
        with self._grad_context():
            _, first, last = self._embed_and_encode(self.preprocess(frame_t), self.preprocess(frame_next))
            return self.vq.delta(first, last)

    def encode(self, frame_t: torch.Tensor, frame_next: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The quantized latent action between two frames (hard nearest-code lookup, no noise).

        Args:
            frame_t: uint8 ``(B, 3, H, W)``, any size (resized to ``image_size``).
            frame_next: uint8 ``(B, 3, H, W)``, the frame ``H`` steps later.

        Returns:
            ``(codes, latents)``: long ``(B, L)`` in ``[0, codebook_size)``, and float ``(B, L, quant_dim)``
            the codebook vectors of those codes.
        """
        z = self.latent_delta(frame_t, frame_next)
        with self._grad_context():
            codes = self.vq.nearest(z)
            return codes, self.vq.codebook[codes]

    def decode(self, frame_t: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        """Reconstruct the next frame from the first frame and given codes.

        Args:
            frame_t: uint8 ``(B, 3, H, W)``.
            codes: Long ``(B, L)``.

        Returns:
            Float ``(B, 3, S, S)`` in [0, 1] pixel units (unclamped).
        """
        with self._grad_context():
            emb = self.patch_embed(self._patchify(self.preprocess(frame_t)))[:, None]
            return self._decode(emb, self.vq.decode(self.vq.codebook[codes]))

    def forward(self, frame_t: torch.Tensor, frame_next: torch.Tensor) -> LAQOutput:
        """Reconstruct ``frame_next`` from ``frame_t`` and the quantized latent action.

        Uses NSVQ noise substitution in training mode and the hard codes in eval mode.

        Args:
            frame_t: uint8 ``(B, 3, H, W)``.
            frame_next: uint8 ``(B, 3, H, W)``.

        Returns:
            Reconstruction, losses and code statistics (:class:`LAQOutput`).
        """
        with self._grad_context():
            x_t, x_next = self.preprocess(frame_t), self.preprocess(frame_next)
            first_emb, first, last = self._embed_and_encode(x_t, x_next)
            context, codes, perplexity, quant_error = self.vq(self.vq.delta(first, last), noise=self.training)
            recon = self._decode(first_emb, context)
            recon_loss = F.mse_loss(recon.float(), x_next.float())
        return LAQOutput(recon, recon_loss, recon_loss, codes, perplexity, quant_error)

    # -- weights --------------------------------------------------------------------------------------------

    def save(self, path: str | Path, size: str) -> None:
        """Write the weights as one safetensors file.

        Args:
            path: File to write.
            size: The preset name recorded in the metadata (checked on load).
        """
        tensors = {k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}
        save_file(tensors, str(path), metadata={"format": FORMAT, "size": size})

    def load(self, path: str | Path, expected_size: str | None = None, strict: bool = True) -> LoadReport:
        """Load weights written by :meth:`save` (all tensors present, same shapes), or an official checkpoint.

        An official LAPA checkpoint is a ``.pt``/``.pth``/``.bin`` state dict, or a safetensors file in the
        official key layout (:mod:`backbones.lapa.official`).

        Args:
            path: The weight file.
            expected_size: If set, the preset name a dcvla file must record (official files carry none).
            strict: For an official file, raise unless it maps fully (every official tensor mapped or
                ignored as unused, none of ours left unfilled, no shape mismatch: true of a complete official
                checkpoint of these dims); with ``strict=False`` the mapped tensors are copied and the rest
                reported.

        Returns:
            The load report (clean for a dcvla file).

        Raises:
            InvalidInputError: Missing file, foreign format, other size, missing or mis-shaped tensors.
        """
        from backbones.hub import resolve_pretrained
        from backbones.lapa import official

        path = resolve_pretrained(path, "LAQ weights")
        if not path.is_file():
            raise InvalidInputError(f"LAQ weights not found: {path}")
        if path.suffix != ".safetensors" or self._is_official_safetensors(path):
            report = official.load_official_laq(self, path)
            if strict and not report.ok:
                d = self.dims
                raise InvalidInputError(
                    f"{path}: official LAQ checkpoint maps only partly onto this LAQ "
                    f"(dim {d.dim}, depth {d.spatial_depth}/{d.temporal_depth}): {report}"
                )
            return report
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
        if meta.get("format") != FORMAT:
            raise InvalidInputError(f"{path} is not a dcvla LAQ file (format {meta.get('format')!r})")
        if expected_size is not None and meta.get("size") != expected_size:
            raise InvalidInputError(f"{path} holds a {meta.get('size')!r} LAQ, expected {expected_size!r}")
        tensors = load_file(str(path))
        own = self.state_dict()
        bad = sorted(k for k in own if k not in tensors or tensors[k].shape != own[k].shape)
        extra = sorted(set(tensors) - set(own))
        if bad or extra:
            raise InvalidInputError(f"{path}: missing/mis-shaped tensors {bad[:5]}, unexpected {extra[:5]}")
        self.load_state_dict(tensors)
        return LoadReport(missing=[], unexpected=[], loaded=len(tensors))

    @staticmethod
    def _is_official_safetensors(path: Path) -> bool:
        """A safetensors file without our format tag whose keys are in the official layout."""
        from safetensors import safe_open

        from backbones.lapa.official import is_official_state_dict

        with safe_open(str(path), framework="pt") as f:
            if (f.metadata() or {}).get("format") == FORMAT:
                return False
            return is_official_state_dict(dict.fromkeys(f.keys()))
