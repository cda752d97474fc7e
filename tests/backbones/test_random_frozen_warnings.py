"""Full-size frozen encoders built without weights warn at build time; tiny (test) ones do not."""

from __future__ import annotations

import warnings

import pytest
import torch

from backbones.lapa.config import LAQConfig
from backbones.video.config import VideoEncoderConfig
from backbones.video.encoders import VJepa2Encoder
from framework.core.errors import RandomFrozenWeightsWarning


def test_vjepa2_vitl_without_weights_warns() -> None:
    # ViT-L is 300 M parameters: built on the meta device (the warning comes before any weight is drawn)
    with (
        torch.device("meta"),
        pytest.warns(RandomFrozenWeightsWarning, match="V-JEPA 2 ViT-L.*encoder_pretrained"),
    ):
        VJepa2Encoder(VideoEncoderConfig(kind="vjepa2", size="vitl", num_frames=64, frozen=True))


def test_lapa_full_without_weights_warns() -> None:
    with torch.device("meta"), pytest.warns(RandomFrozenWeightsWarning, match="LAPA LAQ.*laq_pretrained"):
        LAQConfig(size="full", frozen=True).build()


def test_tiny_and_trainable_encoders_do_not_warn() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", RandomFrozenWeightsWarning)
        VJepa2Encoder(VideoEncoderConfig(kind="vjepa2", size="tiny", num_frames=4, frozen=True))
        LAQConfig(size="tiny", frozen=True).build()
        with torch.device("meta"):
            LAQConfig(size="full", frozen=False).build()  # `dcvla pretrain laq` trains it
