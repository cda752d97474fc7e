"""SeeTraceAct: See (demo video tokens), Trace (visibility-aware trace decoder), Act (action expert)."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from backbones.video.tokens import DemoTokensMixin
from framework.core import (
    WHOLE_BATCH,
    BackboneOutput,
    BatchShard,
    DataRequirements,
    DemoVideo,
    ExtraFeature,
    HookInputs,
    Method,
)
from framework.data.traces import EEF_POS_KEY, trace_key, trace_valid_key
from methods.seetraceact.config import SeeTraceActConfig
from methods.seetraceact.decoder import TraceDecoder
from methods.seetraceact.losses import masked_l1_loss, trace_losses_2d


class SeeTraceActMethod(DemoTokensMixin, Method):
    """The paper's method as one plugin; every Table 4 ablation is a field of :class:`SeeTraceActConfig`.

    Hooks: 32 video tokens (frozen V-JEPA 2 or SigLIP features -> Perceiver Resampler -> VLM width), then
    N = 5 learnable query tokens whose final states z are the visual latent plan; auxiliary losses from the
    trace decoder (training only) on z.

    Batch keys read: ``demo_features`` ``(B, Ntok, C)`` (cached) or ``demo_frames`` ``(B, T, 3, H, W)``
    uint8; in training ``trace_<cam>`` ``(B, N, 2)`` and ``trace_valid_<cam>`` ``(B, N, 1)`` per trace
    camera (2-D) or ``trace_eef`` ``(B, N, 3)`` normalized (3-D).
    """

    config_class = SeeTraceActConfig
    training_only_modules = ("trace_decoder",)

    def __init__(self, config: SeeTraceActConfig, backbone: Any) -> None:
        super().__init__(config, backbone)
        from backbones.video.encoders import build_demo_encoder
        from backbones.video.tokens import DemoVideoTokens, demo_encoder_config

        self.config: SeeTraceActConfig = config
        encoder = build_demo_encoder(demo_encoder_config(config), backbone)
        self.demo_tokens = DemoVideoTokens.for_method(encoder, self.hidden_size, config)
        self.queries = nn.Parameter(0.02 * torch.randn(config.num_trace_points, self.hidden_size))
        self.trace_decoder: TraceDecoder | None = None
        if config.trace != "none":
            self.trace_decoder = TraceDecoder(
                width=self.hidden_size,
                hidden=config.decoder_hidden or self.hidden_size,
                num_views=len(config.trace_cameras),
                mode=config.trace,
                validity_head=config.validity_head,
            )

    # ----------------------------------------------------------------------------------------------------
    # data
    # ----------------------------------------------------------------------------------------------------
    def data_requirements(self) -> DataRequirements:
        """The demo video, and the trace targets at ``t + n * Delta`` for n = 1..N."""
        cfg = self.config
        offsets = cfg.trace_offsets
        extra: list[ExtraFeature] = []
        if cfg.trace == "2d":
            for cam in cfg.trace_cameras:
                extra.append(ExtraFeature(trace_key(cam), offsets, f"trace_{cam}"))
                extra.append(ExtraFeature(trace_valid_key(cam), offsets, f"trace_valid_{cam}"))
        elif cfg.trace == "3d":
            extra.append(ExtraFeature(EEF_POS_KEY, offsets, "trace_eef", normalize=True))
        names = [x.name for x in extra]
        return DataRequirements(
            extra=tuple(extra),
            demo=DemoVideo(num_frames=cfg.num_frames),
            training_only=(*names, *(f"{n}_is_pad" for n in names)),
        )

    # ----------------------------------------------------------------------------------------------------
    # hooks (the demo encoder and its per-episode tokens: DemoTokensMixin)
    # ----------------------------------------------------------------------------------------------------
    def hook_inputs(self, batch: dict[str, Any], training: bool) -> HookInputs:
        """Video tokens ``(B, 32, D)`` from the demo and the query tokens ``(B, N, D)``."""
        video = self.demo_tokens.hook_tokens(batch, training)
        queries = self.queries.unsqueeze(0).expand(video.shape[0], -1, -1)
        return HookInputs(video_tokens=video, query_tokens=queries)

    # ----------------------------------------------------------------------------------------------------
    # trace supervision (training only)
    # ----------------------------------------------------------------------------------------------------
    def decode_traces(self, vl: BackboneOutput) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Decoded traces (training-only decoder; inference never calls this).

        Returns:
            2-D: ``(B, N, V, 2)`` coordinates in ``[0, 1]`` and ``(B, N, V)`` validity probabilities (None
            without a validity head); 3-D: ``(B, N, 3)`` normalized points and None.
        """
        if self.trace_decoder is None:
            raise RuntimeError("this SeeTraceAct config has no trace decoder (trace: none)")
        points, logits = self.trace_decoder(vl.z)
        return points, None if logits is None else torch.sigmoid(logits)

    def predict_traces(self, batch: dict[str, Any], vl: BackboneOutput) -> dict[str, torch.Tensor] | None:
        """The decoded 2-D traces per trace camera, for opt-in visualization (rollout videos) only.

        Returns:
            ``{camera: (B, N, 2)}`` ``(u, v)`` in ``[0, 1]``, NaN where the validity head says the point is
            not visible (probability < 0.5); None for ``trace: 3d`` / ``none`` (no image-space traces).
        """
        if self.config.trace != "2d":
            return None
        points, valid = self.decode_traces(vl)
        if valid is not None:
            points = points.masked_fill((valid < 0.5).unsqueeze(-1), float("nan"))
        return {cam: points[:, :, i] for i, cam in enumerate(self.config.trace_cameras)}

    def auxiliary_losses(
        self, batch: dict[str, Any], vl: BackboneOutput, hooks: HookInputs, shard: BatchShard = WHOLE_BATCH
    ) -> dict[str, torch.Tensor]:
        """``trace_reg`` and ``trace_valid`` (2-D), or ``trace_3d``; none for ``trace: none``."""
        if self.trace_decoder is None:
            return {}
        points, logits = self.trace_decoder(vl.z)
        if self.config.trace == "3d":
            target = batch["trace_eef"].float()
            return {
                "trace_3d": masked_l1_loss(points, target, torch.ones(target.shape[:2], device=target.device))
            }
        cams = self.config.trace_cameras
        target = torch.stack([batch[f"trace_{c}"].float() for c in cams], dim=2)  # (B, N, V, 2)
        valid = torch.stack(
            [batch[f"trace_valid_{c}"].float().reshape(target.shape[:2]) for c in cams], dim=2
        )
        return trace_losses_2d(points, target, valid, logits, self.config.no_validity_targets)

    def loss_weights(self) -> dict[str, float]:
        """``L_total = L_act + lambda_trace (L_reg + lambda_valid L_valid)`` (or ``lambda_trace L_3d``)."""
        cfg = self.config
        return {
            "trace_reg": cfg.lambda_trace,
            "trace_valid": cfg.lambda_trace * cfg.lambda_valid,
            "trace_3d": cfg.lambda_trace,
        }
