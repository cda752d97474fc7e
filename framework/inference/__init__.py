"""Inference: batched rollouts of a trained policy (``batched``) and its inference precision (``precision``).

``from framework.inference import BatchedPolicy, PolicyRunner, EpisodeSession`` loads ``batched`` on first
use, so importing the package stays light.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__all__ = ["BatchedPolicy", "EpisodeSession", "PolicyRunner"]

if TYPE_CHECKING:
    from framework.inference.batched import BatchedPolicy, EpisodeSession, PolicyRunner


def __getattr__(name: str) -> Any:
    if name not in __all__:
        raise AttributeError(f"module 'framework.inference' has no attribute {name!r}")
    value = getattr(importlib.import_module("framework.inference.batched"), name)
    globals()[name] = value
    return value
