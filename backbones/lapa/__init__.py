"""LAPA's latent action quantizer (LAQ): discrete latent actions between two frames.

Import-light: importing the package loads only the config; ``backbones.lapa.laq`` and
``backbones.lapa.train`` import torch.
"""

from backbones.lapa.config import LAQ_PRESETS, LAQConfig, LAQDims

__all__ = ["LAQ_PRESETS", "LAQConfig", "LAQDims"]
