"""ViVLA on the shared backbone: V-JEPA 2 demo tokens (hook 1), LACT queries (hook 2), LAQ labels (hook 3)."""

from __future__ import annotations

import hashlib
import json
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from backbones.video.tokens import DemoTokensMixin
from framework.core import (
    DEMO_FEATURES,
    DEMO_FRAMES,
    WHOLE_BATCH,
    BackboneOutput,
    BatchShard,
    DataRequirements,
    DemoVideo,
    FramePairLabels,
    HookInputs,
    Method,
)
from methods.vivla.config import ViVLAConfig

# batch key of the robot token's precomputed label row (B, L, 1 [+ Q]) (training only): LACTRobotLabeller
ROBOT_LABELS = "lact_robot_labels"
DEMO_LOSS, ROBOT_LOSS = "lact_demo", "lact_robot"


def _fp32(device: torch.device) -> torch.autocast:
    """Autocast off on ``device``: LAQ labels are computed in full precision under mixed precision too."""
    return torch.autocast(device_type=device.type, enabled=False)


def lact_cross_entropy(logits: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
    """Cross-entropy over the codebook, averaged over every code position and token.

    Args:
        logits: ``(B, N, L, K)`` scores of the ``K`` codebook entries at each of ``L`` code positions.
        codes: ``(B, N, L)`` long labels in ``[0, K)``.

    Returns:
        Scalar mean CE.
    """
    return F.cross_entropy(logits.flatten(0, 2).float(), codes.flatten())


def lact_regression(prediction: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
    """Mean squared error to the continuous LAQ latents, averaged over every element.

    Args:
        prediction: ``(B, N, L, Q)`` predicted latents.
        latents: ``(B, N, L, Q)`` targets (pre-quantization ``latent_delta``).

    Returns:
        Scalar MSE.
    """
    return F.mse_loss(prediction.float(), latents.float())


class LACTDemoEncoder(nn.Module):
    """The frozen, cacheable demo encoder: V-JEPA 2 tokens plus the demo segments' LAQ labels.

    Its output rows are ``[video tokens (N), segment codes (S)]`` and, with ``latents``, ``S * L`` more:
    row ``N + s`` holds the ``L`` codes of segment ``s`` as floats in its first ``L`` channels (zeros
    elsewhere; small integers survive the fp16 feature cache exactly) and row ``N + S + s * L + l`` the
    continuous latent of code position ``l`` in its first ``quant_dim`` channels, so the data pipeline
    computes and caches the labels once per demo with the features. :meth:`split` undoes the layout.

    Args:
        video: The frozen V-JEPA 2 encoder (``backbones.video``).
        laq: The frozen LAQ (``backbones.lapa``).
        boundaries: ``S + 1`` indices into the sampled frames (:meth:`ViVLAConfig.segment_boundaries`).
        latents: Also emit the continuous latents (regression targets).
    """

    def __init__(
        self, video: nn.Module, laq: nn.Module, boundaries: tuple[int, ...], latents: bool = False
    ) -> None:
        super().__init__()
        self.video = video
        self.laq = laq
        self.boundaries = boundaries
        self.latents = latents
        self.num_segments = len(boundaries) - 1
        self.code_len = laq.code_seq_len
        self.quant_dim = laq.dims.quant_dim
        width = max(self.code_len, self.quant_dim if latents else 0)
        if video.out_dim < width:
            raise ValueError(f"video width {video.out_dim} < {width} (LAQ code length / latent width)")
        self._laq_fingerprint: tuple[tuple, str] | None = None  # (weights signature, digest)

    @property
    def num_frames(self) -> int:
        """``T`` frames expected per demo."""
        return self.video.num_frames

    @property
    def out_dim(self) -> int:
        """``C``, the width of every output row."""
        return self.video.out_dim

    @property
    def num_tokens(self) -> int:
        """``N``, the video token rows that open the output (the label rows follow them)."""
        return self.video.num_tokens

    def video_features(self, frames: torch.Tensor) -> torch.Tensor:
        """The V-JEPA 2 tokens ``(B, N, C)`` alone (a rollout needs no LAQ labels)."""
        return self.video(frames)

    def segment_codes(self, frames: torch.Tensor) -> torch.Tensor:
        """LAQ codes of each demo segment (no gradient).

        Args:
            frames: ``(B, T, 3, H, W)`` uint8 demo frames.

        Returns:
            ``(B, S, L)`` long codes; segment ``s`` is ``LAQ(frames[:, b_s], frames[:, b_{s+1}])``.
        """
        b, s = frames.shape[0], self.num_segments
        idx = torch.as_tensor(self.boundaries, device=frames.device)
        first = frames[:, idx[:-1]].flatten(0, 1)  # (B*S, 3, H, W)
        last = frames[:, idx[1:]].flatten(0, 1)
        with torch.no_grad(), _fp32(frames.device):
            codes, _ = self.laq.encode(first, last)
        return codes.reshape(b, s, self.code_len)

    def segment_latents(self, frames: torch.Tensor) -> torch.Tensor:
        """Continuous (pre-quantization) LAQ latents of each demo segment (no gradient).

        Args:
            frames: ``(B, T, 3, H, W)`` uint8 demo frames.

        Returns:
            ``(B, S, L, quant_dim)`` float32 ``latent_delta`` of the segments' boundary frames.
        """
        b, s = frames.shape[0], self.num_segments
        idx = torch.as_tensor(self.boundaries, device=frames.device)
        first = frames[:, idx[:-1]].flatten(0, 1)  # (B*S, 3, H, W)
        last = frames[:, idx[1:]].flatten(0, 1)
        with torch.no_grad(), _fp32(frames.device):
            latents = self.laq.latent_delta(first, last)
        return latents.reshape(b, s, self.code_len, self.quant_dim).float()

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """``(B, T, 3, H, W)`` uint8 -> ``(B, N + S [+ S * L], C)`` float32: video tokens, then label rows."""
        tokens = self.video(frames)
        b, _, c = tokens.shape
        codes = self.segment_codes(frames).to(tokens.dtype)
        rows = tokens.new_zeros(b, self.num_segments, c)
        rows[..., : self.code_len] = codes
        parts = [tokens, rows]
        if self.latents:
            latent_rows = tokens.new_zeros(b, self.num_segments * self.code_len, c)
            latent_rows[..., : self.quant_dim] = self.segment_latents(frames).flatten(1, 2).to(tokens.dtype)
            parts.append(latent_rows)
        return torch.cat(parts, dim=1)

    def split(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """Video tokens ``(B, N, C)``, segment codes ``(B, S, L)`` long and latents ``(B, S, L, Q)``.

        Codes and latents are None where ``features`` does not hold them (``(B, N, C)`` features from
        :meth:`ViVLAMethod.prepare_demo` (the video rows only); latents only with ``latents``).
        """
        n, s = self.video.num_tokens, self.num_segments
        allowed = (n, n + s, n + s + s * self.code_len) if self.latents else (n, n + s)
        if features.shape[1] not in allowed:
            raise ValueError(
                f"demo features must have {' or '.join(map(str, allowed))} rows, got {tuple(features.shape)}"
            )
        if features.shape[1] == n:
            return features, None, None
        codes = features[:, n : n + s, : self.code_len].round().long()
        latents = None
        if features.shape[1] > n + s:
            latents = features[:, n + s :, : self.quant_dim].float().unflatten(1, (s, self.code_len))
        return features[:, :n], codes, latents

    def _apply(self, fn: Any, recurse: bool = True) -> LACTDemoEncoder:
        self._laq_fingerprint = None
        return super()._apply(fn, recurse)

    def _load_from_state_dict(self, *args: Any, **kwargs: Any) -> None:
        self._laq_fingerprint = None
        super()._load_from_state_dict(*args, **kwargs)

    def laq_fingerprint(self) -> str:
        """Digest of the LAQ's weights.

        Memoized while no LAQ tensor is replaced, moved or written in place (each tensor's storage and
        version counter are checked, so ``laq.load_state_dict``, an in-place edit or a ``.to()`` rehash).
        """
        from backbones.video.encoders import weights_fingerprint

        state = self.laq.state_dict(keep_vars=True)
        signature = tuple((k, v.data_ptr(), v._version, v.dtype, str(v.device)) for k, v in state.items())
        if self._laq_fingerprint is None or self._laq_fingerprint[0] != signature:
            self._laq_fingerprint = signature, weights_fingerprint(self.laq.state_dict())
        return self._laq_fingerprint[1]

    def cache_key(self) -> str:
        """Digest of the video encoder's key, the LAQ (dims, dtype, weights) and the segment boundaries."""
        payload = {
            "video": self.video.cache_key(),
            "laq_dims": self.laq.dims.model_dump(),
            "laq_weights": self.laq_fingerprint(),
            "boundaries": list(self.boundaries),
            "latents": self.latents,
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


class LACTRobotLabeller(nn.Module):
    """The frozen labeller of the robot LACT token: ``LAQ(o_t, o_{t+H})`` of a batch of frame pairs.

    The data pipeline runs it once per dataset over every frame of every robot episode
    (:class:`framework.core.method.FramePairLabels`) and caches the per-frame tables, so training only looks
    rows up. Output ``(B, L, 1)``: the ``L`` codes as floats (exact in the float32 table); with
    ``latents``, ``(B, L, 1 + Q)``: the code, then the continuous latent ``latent_delta`` of each position.
    :meth:`ViVLAMethod.lact_labels` undoes the layout. The LAQ runs in float32 (autocast off).

    It is built on demand by :meth:`ViVLAMethod.frame_labeller` around the method's demo encoder (whose
    LAQ it shares; never a submodule of the method, so the state dict has one copy of the LAQ).

    Args:
        encoder: The method's :class:`LACTDemoEncoder` (its LAQ and memoized LAQ fingerprint).
        latents: Also emit the continuous latents (``lact_loss: regression``).
    """

    def __init__(self, encoder: LACTDemoEncoder, latents: bool = False) -> None:
        super().__init__()
        self.encoder = encoder
        self.latents = latents

    def forward(self, first: torch.Tensor, last: torch.Tensor) -> torch.Tensor:
        """``(B, 3, h, w)`` uint8 ``o_t`` and ``o_{t+H}`` -> ``(B, L, 1 [+ Q])`` float32."""
        laq = self.encoder.laq
        with torch.no_grad(), _fp32(first.device):
            codes, _ = laq.encode(first, last)
            parts = [codes.float().unsqueeze(-1)]
            if self.latents:
                parts.append(laq.latent_delta(first, last).float())
        return torch.cat(parts, dim=-1)

    def cache_key(self) -> str:
        """Digest of the LAQ (dims, weights) and the row layout (the pipeline adds camera, H and resize)."""
        laq = self.encoder.laq
        payload = {
            "labeller": "vivla-lact-robot-1",
            "laq_dims": laq.dims.model_dump(),
            "laq_weights": self.encoder.laq_fingerprint(),
            "latents": self.latents,
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


class ViVLAMethod(DemoTokensMixin, Method):
    """The ViVLA baseline (paper App. B) as one plugin.

    Hooks: 32 video tokens (frozen V-JEPA 2 features of the demo -> Perceiver Resampler -> VLM width, as
    SeeTraceAct), then ``S + 1 = 9`` learnable LACT query tokens: token ``s < S`` predicts the LAQ codes of
    demo segment ``s``, token ``S`` the robot's subsequent latent action ``LAQ(o_t, o_{t+H})``; auxiliary
    losses (training only): CE of a linear head on the LACT states z against codes of a frozen LAQ, or
    (``lact_loss: regression``) MSE of a linear head to the LAQ's continuous latents.

    Batch keys read: ``demo_features`` ``(B, N + S, C)`` (cached: video tokens + segment-code rows, see
    :class:`LACTDemoEncoder`; ``(B, N, C)`` from :meth:`prepare_demo`) or ``demo_frames``
    ``(B, T, 3, H, W)`` uint8; in training ``lact_robot_labels`` ``(B, L, 1 [+ Q])`` float32, the row ``t``
    of the episode's precomputed ``LAQ(o_t, o_{min(t+H, T-1)})`` table (:class:`LACTRobotLabeller`).
    """

    config_class = ViVLAConfig
    training_only_modules = ("lact_head",)

    def __init__(self, config: ViVLAConfig, backbone: Any) -> None:
        super().__init__(config, backbone)
        from backbones.lapa.config import LAQConfig
        from backbones.video.encoders import build_demo_encoder
        from backbones.video.tokens import DemoVideoTokens, demo_encoder_config

        self.config: ViVLAConfig = config
        self.horizon = backbone.action_horizon
        video = build_demo_encoder(demo_encoder_config(config), backbone)
        laq = LAQConfig(size=config.laq_size, pretrained=config.laq_pretrained, frozen=True).build()
        regression = config.lact_loss == "regression"
        encoder = LACTDemoEncoder(video, laq, config.segment_boundaries(), latents=regression)
        self.demo_tokens = DemoVideoTokens.for_method(encoder, self.hidden_size, config)
        self.num_lact = config.num_demo_segments + 1
        self.queries = nn.Parameter(0.02 * torch.randn(self.num_lact, self.hidden_size))
        self.code_len, self.codebook, self.quant_dim = laq.code_seq_len, laq.codebook_size, laq.dims.quant_dim
        self.lact_width = self.quant_dim if regression else self.codebook  # per code position
        self.lact_head = nn.Linear(self.hidden_size, self.code_len * self.lact_width)

    @property
    def demo_encoder(self) -> LACTDemoEncoder:
        """The frozen, cacheable demo encoder (V-JEPA 2 tokens + the demo segments' LAQ labels)."""
        return self.demo_tokens.encoder

    @property
    def laq(self) -> nn.Module:
        """The frozen LAQ that labels the LACT tokens (training only)."""
        return self.demo_encoder.laq

    # ----------------------------------------------------------------------------------------------------
    # data
    # ----------------------------------------------------------------------------------------------------
    def data_requirements(self) -> DataRequirements:
        """The demo video and the robot label table ``LAQ(o_t, o_{t+H})`` of the LACT camera, precomputed."""
        robot = FramePairLabels(ROBOT_LABELS, offset=self.horizon, camera=self.config.lact_camera)
        return DataRequirements(
            demo=DemoVideo(num_frames=self.config.num_frames),
            frame_labels=(robot,),
            training_only=(ROBOT_LABELS, f"{ROBOT_LABELS}_is_pad"),
        )

    def frame_labeller(self, name: str) -> nn.Module:
        """The frozen LAQ labeller of the robot token (:class:`LACTRobotLabeller`)."""
        if name != ROBOT_LABELS:
            return super().frame_labeller(name)
        return LACTRobotLabeller(self.demo_encoder, latents=self.config.lact_loss == "regression")

    # ----------------------------------------------------------------------------------------------------
    # hooks
    # ----------------------------------------------------------------------------------------------------
    def hook_inputs(self, batch: dict[str, Any], training: bool) -> HookInputs:
        """Video tokens ``(B, 32, D)`` from the demo and the LACT query tokens ``(B, S + 1, D)``."""
        video = self.demo_tokens.hook_tokens(batch, training)
        queries = self.queries.unsqueeze(0).expand(video.shape[0], -1, -1)
        return HookInputs(video_tokens=video, query_tokens=queries)

    # ----------------------------------------------------------------------------------------------------
    # LACT supervision (training only)
    # ----------------------------------------------------------------------------------------------------
    def lact_logits(self, vl: BackboneOutput) -> torch.Tensor:
        """LACT head output of the LACT tokens' final states, ``(B, S + 1, L, W)``.

        ``W`` is the codebook size ``K`` (code scores, ``lact_loss: ce``) or ``quant_dim`` (predicted
        latents, ``lact_loss: regression``).
        """
        z = vl.z[:, -self.num_lact :]
        return self.lact_head(z).unflatten(-1, (self.code_len, self.lact_width))

    def lact_labels(self, batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor]:
        """Frozen-LAQ labels (no gradient) of the demo segments and of the robot.

        ``lact_loss: ce``: codes, long ``(B, S, L)`` and ``(B, L)``; ``regression``: the continuous
        latents ``latent_delta``, float ``(B, S, L, Q)`` and ``(B, L, Q)``. The demo labels come from the
        cached feature rows, or from the LAQ (float32, autocast off) on ``demo_frames``; the robot's are
        looked up: ``lact_robot_labels``, the precomputed ``LAQ(o_t, o_{min(t+H, T-1)})`` row of the
        sample's frame (past the episode end ``o_{t+H}`` is the episode's last frame). The LAQ never runs
        on robot frames here.
        """
        regression = self.config.lact_loss == "regression"
        demo = None
        features = batch.get(DEMO_FEATURES)
        if features is not None:
            demo = self.demo_encoder.split(features)[2 if regression else 1]
        if demo is None:
            encode = self.demo_encoder.segment_latents if regression else self.demo_encoder.segment_codes
            demo = encode(batch[DEMO_FRAMES])
        rows = batch.get(ROBOT_LABELS)
        if rows is None:
            raise KeyError(
                f"vivla: the batch has no {ROBOT_LABELS!r} (the robot token's LAQ labels, precomputed by the "
                "data pipeline from data_requirements().frame_labels)"
            )
        robot = rows[..., 1:].float() if regression else rows[..., 0].round().long()
        return demo, robot

    def auxiliary_losses(
        self, batch: dict[str, Any], vl: BackboneOutput, hooks: HookInputs, shard: BatchShard = WHOLE_BATCH
    ) -> dict[str, torch.Tensor]:
        """``lact_demo`` (mean over the S demo tokens) and ``lact_robot`` (the robot token): CE or MSE."""
        out = self.lact_logits(vl)
        demo, robot = self.lact_labels(batch)
        s = self.config.num_demo_segments
        loss = lact_regression if self.config.lact_loss == "regression" else lact_cross_entropy
        return {
            DEMO_LOSS: loss(out[:, :s], demo.to(out.device)),
            ROBOT_LOSS: loss(out[:, s:], robot.to(out.device).unsqueeze(1)),
        }

    def loss_weights(self) -> dict[str, float]:
        """``L_total = L_act + lambda_lact (L_lact_demo + L_lact_robot)``."""
        return {DEMO_LOSS: self.config.lambda_lact, ROBOT_LOSS: self.config.lambda_lact}
