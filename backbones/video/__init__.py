"""Demo-video encoders, the Perceiver Resampler and the demo-video-tokens component that chains them.

The encoders are V-JEPA 2 and SigLIP per frame; the component is ``backbones.video.tokens.DemoVideoTokens``.

Import-light: importing the package loads only the config; ``backbones.video.encoders``,
``backbones.video.perceiver`` and ``backbones.video.tokens`` import torch and transformers.
"""

from backbones.video.config import VideoEncoderConfig

# State-dict key prefixes of a method's demo encoder and resampler before both moved into its
# ``demo_tokens`` component (checkpoints up to commit eb2b560): a method's ``checkpoint_renames``.
DEMO_TOKENS_RENAMES = {"demo_encoder.": "demo_tokens.encoder.", "resampler.": "demo_tokens.resampler."}

__all__ = ["DEMO_TOKENS_RENAMES", "VideoEncoderConfig"]
