"""``no_demo``: the plain GR00T N1.5 backbone without a demonstration (the paper's Table 4 reference row)."""

from methods.no_demo.config import NoDemoConfig

__all__ = ["NoDemoConfig"]
