"""The demo-video-tokens component: frozen demo encoder -> Perceiver Resampler -> video tokens (hook 1).

SeeTraceAct, Vid2Robot and ViVLA condition the backbone on a demo the same way: a frozen video encoder
(V-JEPA 2, or SigLIP per frame) turns the demo's ``T`` frames into ``N`` feature tokens, cached on disk by
the data pipeline, and a trainable Perceiver Resampler compresses them into ``Nv`` video tokens of the
VLM width. :class:`DemoVideoTokens` is that path, once.

The encoder may emit more rows than its ``N`` video tokens (ViVLA's encoder appends its LAQ label rows to
the cached features): the resampler reads the first ``num_tokens`` rows only.
"""

from __future__ import annotations

from typing import Any, ClassVar, Protocol

import torch
from torch import nn

from backbones.video.config import VideoEncoderConfig
from backbones.video.perceiver import PerceiverResampler
from framework.core.keys import DEMO_FEATURES, DEMO_FRAMES, DEMO_VIDEO_TOKENS

# State-dict key prefixes of a method's demo encoder and resampler before both moved into its
# ``demo_tokens`` component (checkpoints up to commit eb2b560): DemoTokensMixin's ``checkpoint_renames``.
DEMO_TOKENS_RENAMES = {"demo_encoder.": "demo_tokens.encoder.", "resampler.": "demo_tokens.resampler."}


class VideoFeatureEncoder(Protocol):
    """What :class:`DemoVideoTokens` needs of its frozen encoder (an ``nn.Module``).

    Attributes:
        num_frames: ``T`` frames per demo.
        out_dim: ``C``, the width of the video feature tokens.
        num_tokens: ``N``, video feature tokens per demo: the first ``N`` rows of the encoder's output.
    """

    num_frames: int
    out_dim: int
    num_tokens: int

    def __call__(self, frames: torch.Tensor) -> torch.Tensor:
        """``(B, T, 3, H, W)`` uint8 -> the cacheable features ``(B, N [+ extra rows], C)``."""

    def video_features(self, frames: torch.Tensor) -> torch.Tensor:
        """``(B, T, 3, H, W)`` uint8 -> the video feature tokens alone, ``(B, N, C)``."""

    def cache_key(self) -> str:
        """Digest of everything that determines the features (the demo-feature cache's key)."""


class DemoVideoTokens(nn.Module):
    """Demo frames (or their cached features) to video tokens ``(B, Nv, D)``.

    Args:
        encoder: The frozen, cacheable demo encoder (:class:`VideoFeatureEncoder`).
        width: ``D``, the VLM hidden size.
        num_tokens: ``Nv`` video tokens (32 in the paper).
        depth: Perceiver Resampler blocks.
        heads: Its attention heads.
        head_dim: Its head width.
    """

    def __init__(
        self, encoder: nn.Module, width: int, num_tokens: int, depth: int, heads: int, head_dim: int
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.resampler = PerceiverResampler.for_encoder(encoder, width, num_tokens, depth, heads, head_dim)

    @classmethod
    def for_method(cls, encoder: nn.Module, width: int, config: Any) -> DemoVideoTokens:
        """The component sized by a method config's resampler fields.

        Args:
            encoder: The frozen demo encoder.
            width: ``D``, the VLM hidden size.
            config: A method config with ``num_video_tokens``, ``perceiver_depth``, ``perceiver_heads`` and
                ``perceiver_head_dim``.
        """
        return cls(
            encoder,
            width,
            config.num_video_tokens,
            config.perceiver_depth,
            config.perceiver_heads,
            config.perceiver_head_dim,
        )

    @property
    def num_feature_tokens(self) -> int:
        """``N``, the video feature rows the resampler reads."""
        return int(self.encoder.num_tokens)

    def video_features(
        self, features: torch.Tensor | None = None, frames: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The video feature tokens of cached ``features`` or of ``frames`` (encoded without gradient).

        Args:
            features: ``(B, N [+ extra], C)`` cached encoder output, or None.
            frames: ``(B, T, 3, H, W)`` uint8, used when ``features`` is None.

        Returns:
            ``(B, N, C)`` float32.
        """
        if features is None:
            if frames is None:
                raise ValueError("DemoVideoTokens needs demo features or demo frames, got neither")
            with torch.no_grad():
                return self.encoder.video_features(frames).float()
        n = self.num_feature_tokens
        if features.ndim != 3 or features.shape[1] < n:
            raise ValueError(f"demo features must be (B, >= {n}, C), got {tuple(features.shape)}")
        return features[:, :n].float()

    def forward(
        self, features: torch.Tensor | None = None, frames: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Video tokens ``(B, Nv, D)`` of cached ``features`` ``(B, N [+ extra], C)`` or of ``frames``."""
        return self.resampler(self.video_features(features, frames))

    def from_batch(
        self, batch: dict[str, Any], features_key: str = DEMO_FEATURES, frames_key: str = DEMO_FRAMES
    ) -> torch.Tensor:
        """Video tokens ``(B, Nv, D)`` of the batch's cached features or, without them, its frames.

        Args:
            batch: A training or inference batch.
            features_key: Key of the cached features (``demo_features``; ``robot_features``: robot video).
            frames_key: Key of the frames (``demo_frames``; ``robot_frames``).
        """
        return self(batch.get(features_key), batch.get(frames_key))

    def hook_tokens(self, batch: dict[str, Any], training: bool) -> torch.Tensor:
        """The demo's video tokens for hook 1: at inference the ones :meth:`prepare` made for the episode.

        Returns:
            ``(B, Nv, D)``; in training always recomputed (the resampler is being trained).
        """
        prepared = None if training else batch.get(DEMO_VIDEO_TOKENS)
        return self.from_batch(batch) if prepared is None else prepared

    def prepare(self, features: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-episode inference entries from the demo's encoder output (once per episode, no gradient).

        Args:
            features: ``(B, N [+ extra], C)`` output of the encoder (or the demo-feature cache).

        Returns:
            ``demo_features`` ``(B, N, C)`` (the video rows) and ``demo_video_tokens`` ``(B, Nv, D)``.
        """
        video = self.video_features(features)
        return {DEMO_FEATURES: video, DEMO_VIDEO_TOKENS: self.resampler(video)}


def demo_encoder_config(config: Any, kind: str | None = None) -> VideoEncoderConfig:
    """The frozen demo encoder's config from a method config's encoder fields.

    Args:
        config: A method config with ``num_frames`` and ``encoder_image_size`` and, unless ``kind`` is
            given, ``video_encoder``, ``encoder_size`` and ``encoder_pretrained``.
        kind: The encoder kind when the method fixes it (Vid2Robot: ``"siglip"``).
    """
    if kind is not None:
        return VideoEncoderConfig(
            kind=kind, num_frames=config.num_frames, image_size=config.encoder_image_size, frozen=True
        )
    return VideoEncoderConfig(
        kind=config.video_encoder,
        size=config.encoder_size,
        pretrained=config.encoder_pretrained,
        num_frames=config.num_frames,
        image_size=config.encoder_image_size,
        frozen=True,
    )


class DemoTokensMixin:
    """For a method whose demo conditioning is a :class:`DemoVideoTokens` at ``self.demo_tokens``.

    Mixed in before :class:`framework.core.Method`, it gives the method the component's cacheable encoder,
    its once-per-episode video tokens and the checkpoint renames of the move into the component.
    """

    checkpoint_renames: ClassVar[dict[str, str]] = DEMO_TOKENS_RENAMES
    demo_tokens: DemoVideoTokens

    def cacheable_demo_encoder(self) -> nn.Module:
        """The frozen demo encoder: its features are computed once per demo and cached on disk."""
        return self.demo_tokens.encoder

    def prepare_demo(self, demo_frames: torch.Tensor) -> dict[str, torch.Tensor]:
        """A rollout's per-demo entries from ``(B, T, 3, H, W)`` uint8 frames: the video features only.

        The encoder's extra rows (ViVLA's LAQ labels) are training-only, so rollouts skip them.
        """
        return self.prepare_demo_features(self.demo_tokens.video_features(frames=demo_frames))

    def prepare_demo_features(self, features: torch.Tensor) -> dict[str, torch.Tensor]:
        """The resampled video tokens ``(B, Nv, D)`` once per episode (they depend on the demo alone)."""
        return self.demo_tokens.prepare(features)
