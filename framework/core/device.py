"""The device name a run uses: ``device: auto`` resolved (CUDA when a GPU is visible, else the CPU)."""

from __future__ import annotations


def resolve_auto_device(name: str) -> str:
    """``name`` as given, or for ``"auto"`` ``"cuda"`` when CUDA is available and ``"cpu"`` otherwise.

    torch is imported only for ``"auto"``, so that callers which only pass names stay light.

    Args:
        name: A config's ``device`` field (``"auto"``, ``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...).
    """
    if name != "auto":
        return name
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"
