"""Demo-video encoders, the Perceiver Resampler and the demo-video-tokens component that chains them.

The encoders are V-JEPA 2 and SigLIP per frame; the component is ``backbones.video.tokens.DemoVideoTokens``.

Import-light: importing the package loads only the config; ``backbones.video.encoders``,
``backbones.video.perceiver`` and ``backbones.video.tokens`` import torch and transformers.
"""

from backbones.video.config import VideoEncoderConfig

__all__ = ["VideoEncoderConfig"]
