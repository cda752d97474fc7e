"""Demo-video encoders (V-JEPA 2, SigLIP per frame) and the Perceiver Resampler.

Import-light: importing the package loads only the config; ``backbones.video.encoders`` and
``backbones.video.perceiver`` import torch and transformers.
"""

from backbones.video.config import VideoEncoderConfig

__all__ = ["VideoEncoderConfig"]
