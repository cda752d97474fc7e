"""UniSkill on the shared backbone: one skill token of a frozen ISD (hook 1); no query tokens, no aux loss."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from framework.core import DataRequirements, DemoFramePair, ExtraFeature, HookInputs, Method
from framework.data.samples import demo_pair_indices
from methods.uniskill.config import UniSkillConfig

ROBOT_PAIR = "skill_robot_pair"  # batch key of the robot's own (o_t, o_{t+k}) (hindsight, training only)
SKILL_TABLE = "demo_skills"  # batch key of the per-demo skill table (B, L_demo, 64) from prepare_demo


class UniSkillMethod(Method):
    """The UniSkill baseline (paper App. B) as one plugin.

    Hook 1 only: the skill ``s = ISD(frame_j, frame_j')`` ``(B, 64)`` of a frozen ISD is projected by a
    trainable Linear(64 -> D) + LayerNorm to ONE video token (``Nv = 1``); no query tokens; no auxiliary
    loss (the UniSkill policy trains on the action loss only; the FSD is an ISD pretraining objective,
    see ``dcvla pretrain uniskill-isd``).

    Batch keys read (first present wins):

    * training with ``skill_source: robot``: ``skill_robot_pair`` ``(B, 2, 3, H, W)`` uint8, the robot's own
      frames ``(t, min(t + k, L - 1))``;
    * ``demo_skills`` ``(B, L_demo, 64)`` (from :meth:`prepare_demo`, inference) with ``frame_index``
      ``(B,)`` and optionally ``episode_length`` ``(B,)``: the row ``j`` mapped from ``t``;
    * ``demo_pair`` ``(B, 2, 3, H, W)`` uint8, the paired demo's frames ``(j, j')`` from the data layer.
    """

    config_class = UniSkillConfig

    def __init__(self, config: UniSkillConfig, backbone: Any) -> None:
        super().__init__(config, backbone)
        from backbones.uniskill.config import ISDConfig
        from backbones.uniskill.isd import build_isd

        self.config: UniSkillConfig = config
        self.isd = build_isd(
            ISDConfig(
                size=config.isd_size,
                pretrained=config.isd_pretrained,
                depth_pretrained=config.depth_pretrained,
                rgb_pretrained=config.rgb_pretrained,
                frozen=True,
            )
        )
        self.proj = nn.Linear(self.isd.skill_dim, self.hidden_size)
        self.norm = nn.LayerNorm(self.hidden_size)

    # ----------------------------------------------------------------------------------------------------
    # data
    # ----------------------------------------------------------------------------------------------------
    def data_requirements(self) -> DataRequirements:
        """The paired demo's frames ``(j, j + k)`` at each sample's ``t`` (and the own pair for hindsight)."""
        cfg = self.config
        pair = DemoFramePair(
            interval=cfg.skill_interval,
            mapping=cfg.index_mapping,
            image_size=cfg.pair_image_size,
            camera=cfg.demo_camera,
        )
        if cfg.skill_source == "demo":
            return DataRequirements(demo_pair=pair)
        robot = ExtraFeature(cfg.robot_camera, (0, cfg.skill_interval), ROBOT_PAIR)
        return DataRequirements(
            extra=(robot,), demo_pair=pair, training_only=(ROBOT_PAIR, f"{ROBOT_PAIR}_is_pad")
        )

    @torch.no_grad()
    def skill_table(self, demo_frames: torch.Tensor) -> torch.Tensor:
        """Skills of every demo index: row ``j`` is ``ISD(frame_j, frame_min(j + k, L - 1))``.

        Args:
            demo_frames: ``(B, L, 3, H, W)`` uint8, the whole demo at its native frame rate.

        Returns:
            ``(B, L, skill_dim)`` float32.
        """
        b, length = demo_frames.shape[:2]
        k = self.config.skill_interval
        first = torch.arange(length, device=demo_frames.device)
        last = (first + k).clamp_max(length - 1)
        rows = []
        for lo in range(0, length, self.config.table_batch):
            a, z = first[lo : lo + self.config.table_batch], last[lo : lo + self.config.table_batch]
            n = len(a)
            skill = self.isd(demo_frames[:, a].flatten(0, 1), demo_frames[:, z].flatten(0, 1))
            rows.append(skill.reshape(b, n, -1))
        return torch.cat(rows, dim=1)

    def prepare_demo(self, demo_frames: torch.Tensor) -> dict[str, torch.Tensor]:
        """The per-demo skill table ``demo_skills`` ``(B, L_demo, 64)``, computed once per demo."""
        return {SKILL_TABLE: self.skill_table(demo_frames)}

    def demo_indices(
        self, frame_index: torch.Tensor, demo_length: int, episode_length: torch.Tensor | None
    ) -> torch.Tensor:
        """Row ``j`` of the skill table for each step (the data layer's mapping).

        Args:
            frame_index: ``(B,)`` int robot steps ``t``.
            demo_length: ``L_demo``.
            episode_length: ``(B,)`` expected robot episode lengths, or None: the demo's length (then
                ``progress`` indexes like ``raw``).

        Returns:
            ``(B,)`` long indices into the table.
        """
        lengths = [demo_length] * len(frame_index) if episode_length is None else episode_length.tolist()
        idx = [
            demo_pair_indices(
                int(t), int(n), demo_length, self.config.skill_interval, self.config.index_mapping
            )[0]
            for t, n in zip(frame_index.tolist(), lengths, strict=True)
        ]
        return torch.tensor(idx, dtype=torch.long, device=frame_index.device)

    # ----------------------------------------------------------------------------------------------------
    # hooks
    # ----------------------------------------------------------------------------------------------------
    def skill(self, batch: dict[str, Any], training: bool) -> torch.Tensor:
        """``(B, 64)`` frozen-ISD skill for this batch (see the class docstring for the keys)."""
        if training and self.config.skill_source == "robot":
            pair = batch[ROBOT_PAIR]
            return self.isd(pair[:, 0], pair[:, 1])
        table = batch.get(SKILL_TABLE)
        if table is not None:
            if "frame_index" not in batch:
                raise KeyError("uniskill: a demo skill table needs `frame_index` (the robot step t)")
            j = self.demo_indices(batch["frame_index"], table.shape[1], batch.get("episode_length"))
            return table[torch.arange(table.shape[0], device=table.device), j.to(table.device)]
        if "demo_pair" not in batch:
            raise KeyError("uniskill needs `demo_pair` (B, 2, 3, H, W) or `demo_skills` from prepare_demo")
        pair = batch["demo_pair"]
        return self.isd(pair[:, 0], pair[:, 1])

    def hook_inputs(self, batch: dict[str, Any], training: bool) -> HookInputs:
        """One video token ``(B, 1, D)``: LayerNorm(Linear(skill))."""
        skill = self.skill(batch, training).to(self.proj.weight.device)
        token = self.norm(self.proj(skill.to(self.proj.weight.dtype)))
        return HookInputs(video_tokens=token.unsqueeze(1))
