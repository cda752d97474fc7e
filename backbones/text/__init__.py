"""Frozen text encoders for contrastive objectives (SigLIP's text tower)."""

from backbones.text.siglip import TINY_SIGLIP_TEXT, FrozenTextEncoder

__all__ = ["TINY_SIGLIP_TEXT", "FrozenTextEncoder"]
