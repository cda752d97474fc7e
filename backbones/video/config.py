"""``VideoEncoderConfig``: which frozen encoder turns a demonstration video into tokens.

Import-light (no torch at module level): experiment files validate without loading a network.
:func:`backbones.video.encoders.build_demo_encoder` builds the module.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from framework.core.config import StrictModel


class VideoEncoderConfig(StrictModel):
    """The demo-video encoder: V-JEPA 2 (action-aware) or the backbone's SigLIP applied per frame.

    With ``pretrained`` the V-JEPA 2 dimensions come from the checkpoint's ``config.json`` and ``size`` is
    ignored. ``frozen=False`` makes the encoder trainable; its features then cannot be cached
    (:meth:`~backbones.video.encoders.DemoVideoEncoder.cache_key` raises). For ``siglip`` it shares the
    backbone's tower instead of copying it (see ``backbones/video/README.md``).
    """

    kind: Literal["vjepa2", "siglip"] = "vjepa2"  # V-JEPA 2 (action-aware) or the backbone's SigLIP per frame
    size: Literal["tiny", "small", "vitl"] = "vitl"  # V-JEPA 2 dims preset (ignored for siglip / pretrained)
    pretrained: str | None = None  # local dir with the HF V-JEPA 2 checkpoint (config.json + safetensors)
    num_frames: int = Field(64, ge=1)  # frames sampled uniformly over the demo
    image_size: int | None = Field(None, ge=1)  # None: the encoder's own (vjepa2 crop_size; siglip tower's)
    frozen: bool = True  # no gradients into the encoder (required for the feature cache)
