"""Vid2Robot's training-only heads: one-query attention pools, projections and contrastive temperatures."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from framework.core.shard import WHOLE_BATCH, BatchShard
from methods.vid2robot.losses import global_sigmoid_contrastive_loss


class AttentionPool(nn.Module):
    """One learned query attends over a set of tokens: one embedding per sample (Fig. 4's "V-V Pool").

    Args:
        width: Token width ``W``.
        heads: Attention heads (must divide ``width``).
    """

    def __init__(self, width: int, heads: int) -> None:
        super().__init__()
        if width % heads:
            raise ValueError(f"pool heads ({heads}) must divide the token width ({width})")
        self.query = nn.Parameter(0.02 * torch.randn(1, 1, width))
        self.norm = nn.LayerNorm(width)
        self.attention = nn.MultiheadAttention(width, heads, batch_first=True)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """Pool.

        Args:
            tokens: ``(B, N, W)``.

        Returns:
            ``(B, W)``.
        """
        keys = self.norm(tokens)
        query = self.query.expand(tokens.shape[0], -1, -1).to(keys.dtype)
        pooled, _ = self.attention(query, keys, keys, need_weights=False)
        return pooled[:, 0]


class ContrastiveHead(nn.Module):
    """Attention pool, then a linear projection to the shared width, L2-normalized.

    Args:
        width: Token width ``W``.
        embed_dim: Shared embedding width ``d``.
        heads: Pool attention heads.
    """

    def __init__(self, width: int, embed_dim: int, heads: int) -> None:
        super().__init__()
        self.pool = AttentionPool(width, heads)
        self.proj = nn.Linear(width, embed_dim)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """``(B, N, W)`` tokens -> ``(B, d)`` unit-norm embeddings."""
        return F.normalize(self.proj(self.pool(tokens)), dim=-1)


class SigmoidContrastive(nn.Module):
    """A sigmoid contrastive loss with its own learnable ``t'`` (``tau = exp(t')``) and bias ``b``.

    Args:
        init_logit_scale: Initial ``t'`` (SigLIP: ``log 10``).
        init_bias: Initial ``b`` (SigLIP: -10).
    """

    def __init__(self, init_logit_scale: float, init_bias: float) -> None:
        super().__init__()
        self.logit_scale = nn.Parameter(torch.tensor(float(init_logit_scale)))
        self.logit_bias = nn.Parameter(torch.tensor(float(init_bias)))

    def forward(
        self,
        z1: torch.Tensor,
        z2: torch.Tensor,
        positives: torch.Tensor | None = None,
        shard: BatchShard = WHOLE_BATCH,
    ) -> torch.Tensor:
        """:func:`~methods.vid2robot.losses.global_sigmoid_contrastive_loss` of ``(b, d)`` embeddings.

        Args:
            z1: ``(b, d)`` unit-norm embeddings.
            z2: ``(b, d)`` unit-norm embeddings.
            positives: ``(B, B)`` bool over the global batch (None: only ``(i, i)``).
            shard: This process's rows of the global batch (pairs are taken over the global batch).
        """
        return global_sigmoid_contrastive_loss(z1, z2, self.logit_scale, self.logit_bias, positives, shard)


class Vid2RobotContrastive(nn.Module):
    """Everything VVCL and VTCL train besides the resampler; never called at inference.

    VVCL: the V-V head pools the prompt's and the robot video's tokens; ``L_VVCL = sigma'(Z_robot,
    Z_prompt)``. VTCL: the V-T head pools the video tokens, the text embedding is projected to the same
    width; ``L_VTCL = (sigma'(Z_prompt, Z_text) + sigma'(Z_robot, Z_text)) / 2`` with VVCL on, and
    ``sigma'(Z_prompt, Z_text)`` without the robot video.

    Args:
        width: Video-token width (the VLM width ``D``).
        text_dim: Text-embedding width of the frozen text encoder.
        embed_dim: Shared embedding width ``d``.
        heads: Pool attention heads.
        vvcl: Build the V-V head and its temperature.
        init_logit_scale: Initial ``t'`` of each loss.
        init_bias: Initial ``b`` of each loss.
    """

    def __init__(
        self,
        width: int,
        text_dim: int,
        embed_dim: int,
        heads: int,
        vvcl: bool,
        init_logit_scale: float,
        init_bias: float,
    ) -> None:
        super().__init__()
        self.vt_head = ContrastiveHead(width, embed_dim, heads)
        self.text_proj = nn.Linear(text_dim, embed_dim)
        self.vtcl = SigmoidContrastive(init_logit_scale, init_bias)
        self.vv_head: ContrastiveHead | None = None
        self.vvcl: SigmoidContrastive | None = None
        if vvcl:
            self.vv_head = ContrastiveHead(width, embed_dim, heads)
            self.vvcl = SigmoidContrastive(init_logit_scale, init_bias)

    def forward(
        self,
        prompt: torch.Tensor,
        text: torch.Tensor,
        text_positives: torch.Tensor,
        robot: torch.Tensor | None = None,
        pair_positives: torch.Tensor | None = None,
        shard: BatchShard = WHOLE_BATCH,
    ) -> dict[str, torch.Tensor]:
        """The contrastive losses of one batch (pairs over the global batch when ``shard`` is part of it).

        Args:
            prompt: ``(b, Nv, D)`` resampled prompt (demo) video tokens.
            text: ``(b, text_dim)`` frozen text embeddings of the instructions.
            text_positives: ``(B, B)`` bool over the global batch, VTCL positives (same instruction).
            robot: ``(b, Nv, D)`` resampled tokens of the robot's own video (needed with VVCL).
            pair_positives: ``(B, B)`` bool over the global batch, VVCL positives (same training pair).
            shard: This process's rows of the global batch.

        Returns:
            ``{"vtcl": scalar}``, plus ``"vvcl"`` with VVCL on.
        """
        z_text = F.normalize(self.text_proj(text.to(self.text_proj.weight.dtype)), dim=-1)
        vtcl = self.vtcl(self.vt_head(prompt), z_text, text_positives, shard)
        if self.vv_head is None or self.vvcl is None:
            return {"vtcl": vtcl}
        if robot is None:
            raise ValueError("VVCL needs the robot video's tokens")
        vtcl = (vtcl + self.vtcl(self.vt_head(robot), z_text, text_positives, shard)) / 2
        vvcl = self.vvcl(self.vv_head(robot), self.vv_head(prompt), pair_positives, shard)
        return {"vvcl": vvcl, "vtcl": vtcl}
