"""``vivla``: ViVLA on the shared backbone: V-JEPA 2 demo tokens and 9 LACT latent-action query tokens."""

from methods.vivla.config import ViVLAConfig

__all__ = ["ViVLAConfig"]
