"""``goal_image``: goal-frame patch tokens, query tokens and an action-chunk-mean auxiliary loss."""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from dcvla_goal_image.config import GoalImageConfig
from framework.core import (
    WHOLE_BATCH,
    BackboneOutput,
    BatchShard,
    DataRequirements,
    DemoVideo,
    HookInputs,
    Method,
)


class GoalImageMethod(Method):
    """See :class:`GoalImageConfig`. Batch keys read: ``demo_frames`` (B, T, 3, h, w) uint8."""

    config_class = GoalImageConfig
    training_only_modules = ("chunk_head",)

    def __init__(self, config: GoalImageConfig, backbone: Any) -> None:
        super().__init__(config, backbone)
        self.config: GoalImageConfig = config
        patch_dim = 3 * config.patch_size**2
        num_patches = (config.image_size // config.patch_size) ** 2
        self.patch_proj = nn.Linear(patch_dim, self.hidden_size)
        self.patch_pos = nn.Parameter(0.02 * torch.randn(num_patches, self.hidden_size))
        self.queries = nn.Parameter(0.02 * torch.randn(config.num_query_tokens, self.hidden_size))
        self.chunk_head = nn.Linear(self.hidden_size, backbone.config.max_action_dim)

    def data_requirements(self) -> DataRequirements:
        """Two demo frames (first and last); the last is the goal."""
        return DataRequirements(demo=DemoVideo(num_frames=2, image_size=self.config.image_size))

    def hook_inputs(self, batch: dict[str, Any], training: bool) -> HookInputs:
        """Goal patches as video tokens ``(B, P, D)`` and the learnable queries ``(B, Nq, D)``."""
        goal = batch["demo_frames"][:, -1].float() / 255.0  # (B, 3, h, w)
        goal = F.interpolate(goal, size=self.config.image_size, mode="bilinear", align_corners=False)
        patches = F.unfold(goal, kernel_size=self.config.patch_size, stride=self.config.patch_size)
        video = self.patch_proj(patches.transpose(1, 2)) + self.patch_pos  # (B, P, D)
        queries = self.queries.unsqueeze(0).expand(goal.shape[0], -1, -1)
        return HookInputs(video_tokens=video, query_tokens=queries if queries.shape[1] else None)

    def auxiliary_losses(
        self, batch: dict[str, Any], vl: BackboneOutput, hooks: HookInputs, shard: BatchShard = WHOLE_BATCH
    ) -> dict[str, torch.Tensor]:
        """``chunk_mean``: MSE between the head's output on mean(z) and the mean of the real action rows."""
        if self.config.chunk_mean_weight == 0 or vl.z.shape[1] == 0:
            return {}
        actions = batch["actions"]  # (B, H, A)
        real = (~batch["action_is_pad"]).unsqueeze(-1).to(actions.dtype)  # (B, H, 1)
        target = (actions * real).sum(1) / real.sum(1).clamp_min(1.0)  # (B, A)
        prediction = self.chunk_head(vl.z.mean(dim=1))[:, : actions.shape[-1]]
        return {"chunk_mean": F.mse_loss(prediction.float(), target.float())}

    def loss_weights(self) -> dict[str, float]:
        """``chunk_mean`` weighted by the config."""
        return {"chunk_mean": self.config.chunk_mean_weight}
