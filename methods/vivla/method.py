"""ViVLA on the shared backbone: V-JEPA 2 demo tokens (hook 1), LACT queries (hook 2), LAQ CE (hook 3)."""

from __future__ import annotations

import hashlib
import json
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from framework.hooks import BackboneOutput, HookInputs
from framework.method import DataRequirements, DemoVideo, ExtraFeature, Method
from methods.vivla.config import ViVLAConfig

ROBOT_FRAMES = "lact_robot_frames"  # batch key of (o_t, o_{t+H}) from the LACT camera (training only)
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


class LACTDemoEncoder(nn.Module):
    """The frozen, cacheable demo encoder: V-JEPA 2 tokens plus the demo segments' LAQ codes.

    Its output rows are ``[video tokens (N), segment codes (S)]``: row ``N + s`` holds the ``L`` codes of
    segment ``s`` as floats in its first ``L`` channels (zeros elsewhere; small integers survive the fp16
    feature cache exactly), so the data pipeline computes and caches the labels once per demo with the
    features. :meth:`split` undoes the layout.

    Args:
        video: The frozen V-JEPA 2 encoder (``backbones.video``).
        laq: The frozen LAQ (``backbones.lapa``).
        boundaries: ``S + 1`` indices into the sampled frames (:meth:`ViVLAConfig.segment_boundaries`).
    """

    def __init__(self, video: nn.Module, laq: nn.Module, boundaries: tuple[int, ...]) -> None:
        super().__init__()
        self.video = video
        self.laq = laq
        self.boundaries = boundaries
        self.num_segments = len(boundaries) - 1
        self.code_len = laq.code_seq_len
        if video.out_dim < self.code_len:
            raise ValueError(f"video width {video.out_dim} < LAQ code length {self.code_len}")
        self._laq_fingerprint: str | None = None

    @property
    def num_frames(self) -> int:
        """``T`` frames expected per demo."""
        return self.video.num_frames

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

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """``(B, T, 3, H, W)`` uint8 -> ``(B, N + S, C)`` float32: video tokens, then the code rows."""
        tokens = self.video(frames)
        codes = self.segment_codes(frames).to(tokens.dtype)
        rows = tokens.new_zeros(tokens.shape[0], self.num_segments, tokens.shape[2])
        rows[..., : self.code_len] = codes
        return torch.cat([tokens, rows], dim=1)

    def split(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Video tokens ``(B, N, C)`` and segment codes ``(B, S, L)`` long (None if ``features`` has none)."""
        n = self.video.num_tokens
        if features.shape[1] == n:
            return features, None
        if features.shape[1] != n + self.num_segments:
            raise ValueError(
                f"demo features must have {n} or {n + self.num_segments} rows, got {tuple(features.shape)}"
            )
        codes = features[:, n:, : self.code_len].round().long()
        return features[:, :n], codes

    def _apply(self, fn: Any, recurse: bool = True) -> LACTDemoEncoder:
        self._laq_fingerprint = None
        return super()._apply(fn, recurse)

    def _load_from_state_dict(self, *args: Any, **kwargs: Any) -> None:
        self._laq_fingerprint = None
        super()._load_from_state_dict(*args, **kwargs)

    def cache_key(self) -> str:
        """Digest of the video encoder's key, the LAQ (dims, dtype, weights) and the segment boundaries."""
        from backbones.video.encoders import weights_fingerprint

        if self._laq_fingerprint is None:
            self._laq_fingerprint = weights_fingerprint(self.laq.state_dict())
        payload = {
            "video": self.video.cache_key(),
            "laq_dims": self.laq.dims.model_dump(),
            "laq_weights": self._laq_fingerprint,
            "boundaries": list(self.boundaries),
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


class ViVLAMethod(Method):
    """The ViVLA baseline (paper App. B) as one plugin.

    Hooks: 32 video tokens (frozen V-JEPA 2 features of the demo -> Perceiver Resampler -> VLM width, as
    SeeTraceAct), then ``S + 1 = 9`` learnable LACT query tokens: token ``s < S`` predicts the LAQ codes of
    demo segment ``s``, token ``S`` the robot's subsequent latent action ``LAQ(o_t, o_{t+H})``; auxiliary
    losses (training only): CE of a linear head on the LACT states z against codes of a frozen LAQ.

    Batch keys read: ``demo_features`` ``(B, N + S, C)`` (cached: video tokens + segment-code rows, see
    :class:`LACTDemoEncoder`; ``(B, N, C)`` from :meth:`prepare_demo`) or ``demo_frames``
    ``(B, T, 3, H, W)`` uint8; in training ``lact_robot_frames`` ``(B, 2, 3, H, W)`` uint8 (o_t, o_{t+H}).
    """

    config_class = ViVLAConfig
    training_only_modules = ("lact_head",)

    def __init__(self, config: ViVLAConfig, backbone: Any) -> None:
        super().__init__(config, backbone)
        from backbones.lapa.config import LAQConfig
        from backbones.video.config import VideoEncoderConfig
        from backbones.video.encoders import build_demo_encoder
        from backbones.video.perceiver import PerceiverResampler

        self.config: ViVLAConfig = config
        self.horizon = int(backbone.config.action_horizon)
        video = build_demo_encoder(
            VideoEncoderConfig(
                kind=config.video_encoder,
                size=config.encoder_size,
                pretrained=config.encoder_pretrained,
                num_frames=config.num_frames,
                image_size=config.encoder_image_size,
                frozen=True,
            ),
            backbone,
        )
        laq = LAQConfig(size=config.laq_size, pretrained=config.laq_pretrained, frozen=True).build()
        self.demo_encoder = LACTDemoEncoder(video, laq, config.segment_boundaries())
        self.resampler = PerceiverResampler(
            in_dim=video.out_dim,
            out_dim=self.hidden_size,
            num_latents=config.num_video_tokens,
            depth=config.perceiver_depth,
            heads=config.perceiver_heads,
            head_dim=config.perceiver_head_dim,
            max_tokens=video.num_tokens,
        )
        self.num_lact = config.num_demo_segments + 1
        self.queries = nn.Parameter(0.02 * torch.randn(self.num_lact, self.hidden_size))
        self.code_len, self.codebook = laq.code_seq_len, laq.codebook_size
        self.lact_head = nn.Linear(self.hidden_size, self.code_len * self.codebook)

    @property
    def laq(self) -> nn.Module:
        """The frozen LAQ that labels the LACT tokens (training only)."""
        return self.demo_encoder.laq

    # ----------------------------------------------------------------------------------------------------
    # data
    # ----------------------------------------------------------------------------------------------------
    def data_requirements(self) -> DataRequirements:
        """The demo video and, for the robot label, the LACT camera at ``t`` and ``t + H``."""
        robot = ExtraFeature(self.config.lact_camera, (0, self.horizon), ROBOT_FRAMES)
        return DataRequirements(
            extra=(robot,),
            demo=DemoVideo(num_frames=self.config.num_frames),
            training_only=(ROBOT_FRAMES, f"{ROBOT_FRAMES}_is_pad"),
        )

    def cacheable_demo_encoder(self) -> nn.Module:
        """V-JEPA 2 + frozen LAQ: features and segment codes are computed once per demo and cached."""
        return self.demo_encoder

    def prepare_demo(self, demo_frames: torch.Tensor) -> dict[str, torch.Tensor]:
        """A rollout's per-demo entries: the V-JEPA 2 features only (the LAQ labels are training-only)."""
        with torch.no_grad():
            return {"demo_features": self.demo_encoder.video(demo_frames)}

    # ----------------------------------------------------------------------------------------------------
    # hooks
    # ----------------------------------------------------------------------------------------------------
    def hook_inputs(self, batch: dict[str, Any], training: bool) -> HookInputs:
        """Video tokens ``(B, 32, D)`` from the demo and the LACT query tokens ``(B, S + 1, D)``."""
        features = batch.get("demo_features")
        if features is None:
            with torch.no_grad():
                features = self.demo_encoder.video(batch["demo_frames"])
        else:
            features = self.demo_encoder.split(features)[0]
        video = self.resampler(features.float())
        queries = self.queries.unsqueeze(0).expand(video.shape[0], -1, -1)
        return HookInputs(video_tokens=video, query_tokens=queries)

    # ----------------------------------------------------------------------------------------------------
    # LACT supervision (training only)
    # ----------------------------------------------------------------------------------------------------
    def lact_logits(self, vl: BackboneOutput) -> torch.Tensor:
        """``(B, S + 1, L, K)`` codebook scores of the LACT tokens' final states."""
        z = vl.z[:, -self.num_lact :]
        return self.lact_head(z).unflatten(-1, (self.code_len, self.codebook))

    def lact_labels(self, batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor]:
        """Frozen-LAQ labels (no gradient): demo segments ``(B, S, L)`` and the robot's ``(B, L)`` long.

        The demo codes come from the cached feature rows, or from the LAQ on ``demo_frames``; the robot's
        from ``LAQ(o_t, o_{t+H})`` on ``lact_robot_frames`` (past the episode end, ``o_{t+H}`` is the
        episode's last frame, as the data layer clamps it). The LAQ runs in float32 (autocast off).
        """
        demo_codes = None
        features = batch.get("demo_features")
        if features is not None:
            demo_codes = self.demo_encoder.split(features)[1]
        if demo_codes is None:
            demo_codes = self.demo_encoder.segment_codes(batch["demo_frames"])
        frames = batch[ROBOT_FRAMES]
        with torch.no_grad(), _fp32(frames.device):
            robot_codes, _ = self.laq.encode(frames[:, 0], frames[:, 1])
        return demo_codes, robot_codes

    def auxiliary_losses(self, batch: dict[str, Any], vl: BackboneOutput) -> dict[str, torch.Tensor]:
        """``lact_demo`` (mean CE over the S demo tokens) and ``lact_robot`` (CE of the robot token)."""
        logits = self.lact_logits(vl)
        demo_codes, robot_codes = self.lact_labels(batch)
        s = self.config.num_demo_segments
        demo_codes = demo_codes.to(logits.device)
        robot_codes = robot_codes.to(logits.device)
        return {
            DEMO_LOSS: lact_cross_entropy(logits[:, :s], demo_codes),
            ROBOT_LOSS: lact_cross_entropy(logits[:, s:], robot_codes.unsqueeze(1)),
        }

    def loss_weights(self) -> dict[str, float]:
        """``L_total = L_act + lambda_lact (L_lact_demo + L_lact_robot)``."""
        return {DEMO_LOSS: self.config.lambda_lact, ROBOT_LOSS: self.config.lambda_lact}
