"""``seetraceact``: visibility-aware latent planning from demonstration videos (the paper's method)."""

from methods.seetraceact.config import SeeTraceActConfig

__all__ = ["SeeTraceActConfig"]
