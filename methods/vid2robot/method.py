"""Vid2Robot on the shared backbone: SigLIP demo tokens (hook 1), VVCL and VTCL losses (hook 3)."""

from __future__ import annotations

from typing import Any

import torch

from backbones.video.tokens import DemoTokensMixin
from framework.core import (
    EPISODE_INDEX,
    INSTRUCTION,
    ROBOT_FEATURES,
    ROBOT_FRAMES,
    WHOLE_BATCH,
    BackboneOutput,
    BatchShard,
    DataRequirements,
    DemoVideo,
    HookInputs,
    Method,
)
from methods.vid2robot.config import Vid2RobotConfig
from methods.vid2robot.heads import Vid2RobotContrastive
from methods.vid2robot.losses import global_positives

ROBOT_KEYS = (ROBOT_FRAMES, ROBOT_FEATURES)  # batch keys of the robot's own video (training only)


class Vid2RobotMethod(DemoTokensMixin, Method):
    """The Vid2Robot baseline (paper App. B) as one plugin.

    Hooks: 32 video tokens (frozen per-frame SigLIP features of the demo -> Perceiver Resampler -> VLM
    width); no query tokens; auxiliary losses VVCL (prompt video vs the robot's own video of the same
    training pair, both through the same encoder and resampler) and VTCL (pooled video vs the frozen text
    embedding of the instruction), training only.

    Batch keys read: ``demo_features`` ``(B, Ntok, C)`` (cached) or ``demo_frames`` ``(B, T, 3, H, W)``
    uint8; in training ``instruction``, ``episode_index`` and, with VVCL, ``robot_features`` or
    ``robot_frames`` (the same shapes as the demo's).
    """

    config_class = Vid2RobotConfig
    training_only_modules = ("contrastive", "text_encoder")

    def __init__(self, config: Vid2RobotConfig, backbone: Any) -> None:
        super().__init__(config, backbone)
        from backbones.text.siglip import FrozenTextEncoder
        from backbones.video.encoders import build_demo_encoder
        from backbones.video.tokens import DemoVideoTokens, demo_encoder_config

        self.config: Vid2RobotConfig = config
        encoder = build_demo_encoder(demo_encoder_config(config, kind="siglip"), backbone)
        self.demo_tokens = DemoVideoTokens.for_method(encoder, self.hidden_size, config)
        self.text_encoder = FrozenTextEncoder(
            config.text_encoder, config.text_tokenizer, max_length=config.text_max_length
        )
        self.contrastive = Vid2RobotContrastive(
            width=self.hidden_size,
            text_dim=self.text_encoder.out_dim,
            embed_dim=config.embed_dim,
            heads=config.pool_heads,
            vvcl=config.vvcl is not False,  # unresolved (no data context): on, as cross-embodiment
            init_logit_scale=config.init_logit_scale,
            init_bias=config.init_bias,
        )

    # ----------------------------------------------------------------------------------------------------
    # data
    # ----------------------------------------------------------------------------------------------------
    def data_requirements(self) -> DataRequirements:
        """The demo video and, with VVCL, the robot episode's own video (training only)."""
        cfg = self.config
        video = DemoVideo(num_frames=cfg.num_frames)
        if cfg.vvcl is False:
            return DataRequirements(demo=video)
        return DataRequirements(
            demo=video,
            robot_video=DemoVideo(num_frames=cfg.num_frames, camera=cfg.robot_camera),
            training_only=ROBOT_KEYS,
        )

    # ----------------------------------------------------------------------------------------------------
    # hooks (the demo encoder and its per-episode tokens: DemoTokensMixin)
    # ----------------------------------------------------------------------------------------------------
    def hook_inputs(self, batch: dict[str, Any], training: bool) -> HookInputs:
        """Video tokens ``(B, 32, D)`` from the demo; no query tokens."""
        video = self.demo_tokens.hook_tokens(batch, training)
        # the contrastive losses read the resampled tokens before the VLM: carried to auxiliary_losses
        return HookInputs(video_tokens=video, context={"prompt": video} if training else {})

    # ----------------------------------------------------------------------------------------------------
    # contrastive losses (training only)
    # ----------------------------------------------------------------------------------------------------
    def auxiliary_losses(
        self, batch: dict[str, Any], vl: BackboneOutput, hooks: HookInputs, shard: BatchShard = WHOLE_BATCH
    ) -> dict[str, torch.Tensor]:
        """``vvcl`` (with VVCL on) and ``vtcl``, from the resampled tokens (before the VLM).

        Under data parallelism the pairs are those of the global batch (``shard``), as with one process.
        """
        prompt = hooks.context.get("prompt")
        if prompt is None:  # hook inputs made without training=True: resample
            prompt = self.demo_tokens.from_batch(batch)
        instructions = list(batch[INSTRUCTION])
        text = self.text_encoder(instructions)
        text_positives = global_positives(instructions, shard).to(prompt.device)
        if self.config.vvcl is False:
            return self.contrastive(prompt, text, text_positives, shard=shard)
        robot = self.demo_tokens.from_batch(batch, ROBOT_FEATURES, ROBOT_FRAMES)
        pair_positives = global_positives(batch[EPISODE_INDEX], shard).to(prompt.device)
        return self.contrastive(prompt, text, text_positives, robot, pair_positives, shard)

    def loss_weights(self) -> dict[str, float]:
        """``L_total = L_act + lambda_vvcl L_VVCL + lambda_vtcl L_VTCL``."""
        return {"vvcl": self.config.lambda_vvcl, "vtcl": self.config.lambda_vtcl}
