"""Closed-loop evaluation of trained runs on their benchmark's evaluation episodes (``dcvla eval``).

``evaluate(run_dir, overrides=None, progress=True, ...) -> summary`` is the entry point
(:mod:`framework.evaluation.evaluator`); it is imported lazily so that environment worker processes, which
import :mod:`framework.evaluation.workers`, never load torch.
"""

from __future__ import annotations

from typing import Any


def __getattr__(name: str) -> Any:
    if name == "evaluate":
        from framework.evaluation.evaluator import evaluate

        return evaluate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["evaluate"]
