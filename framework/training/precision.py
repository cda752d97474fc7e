"""The precision a training run computes in: ``train.mixed_precision`` resolved for the machine.

bf16 autocast pays only where the hardware multiplies bf16 natively: CUDA GPUs that support it, and CPUs
with AMX tiles or AVX512-BF16 (oneDNN's bf16 kernels). On a CPU without either (e.g. an AVX2-only AMD
EPYC) PyTorch emulates bf16 matmuls: measured on such a 2-core machine (torch 2.13.0, one thread), a
``(1024, 256) x (256, 768)`` matmul took 358 ms in bf16 against 11.8 ms in fp32 (30x), and a ``small``
training step of batch 16 at three cameras 41 s against 3.2 s (13x). ``auto`` picks bf16 where it is
native and fp32 elsewhere; an explicit ``bf16`` is kept (the user asked for it) with a warning there.
"""

from __future__ import annotations

import logging
from typing import Any

import torch
from accelerate import Accelerator
from accelerate.state import AcceleratorState

log = logging.getLogger(__name__)

BF16 = "bf16"  # accelerate's mixed_precision value for bf16 autocast
FP32 = "no"  # accelerate's mixed_precision value for none


def cpu_has_native_bf16() -> bool:
    """Whether this CPU multiplies bf16 in hardware (AMX tiles or AVX512-BF16), as PyTorch detects it."""
    return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())


def cuda_has_bf16() -> bool:
    """Whether the current CUDA device supports bf16 (False without CUDA)."""
    return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())


def resolve_mixed_precision(setting: str, device_type: str) -> str:
    """Accelerate's ``mixed_precision`` (``"no"`` or ``"bf16"``) for a ``train.mixed_precision`` setting.

    Args:
        setting: ``train.mixed_precision``: ``"no"``, ``"bf16"`` or ``"auto"``.
        device_type: ``"cpu"`` or ``"cuda"`` (``train.device`` through
            :func:`framework.core.device.resolve_auto_device`).

    Returns:
        ``"bf16"`` for ``bf16``, and for ``auto`` where the device has native bf16; ``"no"`` otherwise.
    """
    if setting == FP32:
        return FP32
    native = cuda_has_bf16() if device_type == "cuda" else cpu_has_native_bf16()
    if setting == BF16:
        if device_type == "cpu" and not native:
            log.warning(
                "train.mixed_precision: bf16 on a CPU without native bf16 (no AMX, no AVX512-BF16; PyTorch "
                "capability %s): bf16 matmuls are emulated, ~10-30x slower than fp32 here; "
                "train.mixed_precision: auto uses fp32 on such CPUs",
                torch.backends.cpu.get_cpu_capability(),
            )
        return BF16
    if setting != "auto":
        raise ValueError(f"train.mixed_precision: expected 'no', 'bf16' or 'auto', got {setting!r}")
    chosen = BF16 if native else FP32
    log.info(
        "train.mixed_precision: auto -> %s (%s %s native bf16)",
        "bf16" if chosen == BF16 else "fp32",
        device_type,
        "with" if native else "without",
    )
    return chosen


def make_accelerator(mixed_precision: str, cpu: bool, **kwargs: Any) -> Accelerator:
    """An ``Accelerator`` with ``mixed_precision``, also after one with another precision in this process.

    accelerate keeps one ``AcceleratorState`` per process and refuses a second ``Accelerator`` with a
    different ``mixed_precision`` ("AcceleratorState has already been initialized"); a grid whose cells
    resolve differently (``dcvla run`` trains them in one process) or a second run after one in a test
    would hit that. The precision part of the state is dropped then; the process group (``PartialState``)
    is kept.

    Args:
        mixed_precision: ``"no"`` or ``"bf16"`` (:func:`resolve_mixed_precision`).
        cpu: Force the CPU.
        **kwargs: Further ``Accelerator`` arguments.
    """
    state = AcceleratorState._shared_state
    if state and state.get("_mixed_precision") not in (None, mixed_precision):
        AcceleratorState._reset_state(reset_partial_state=False)
    return Accelerator(mixed_precision=mixed_precision, cpu=cpu, **kwargs)
