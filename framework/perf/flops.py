"""Model FLOPs of a training step and this machine's measured bf16 matmul peak (for MFU)."""

from __future__ import annotations

from collections.abc import Callable

import torch

from framework.perf.measure import median_time


def count_flops(fn: Callable[[], None]) -> int:
    """FLOPs of the aten ops run by ``fn()`` (e.g. one forward + backward), by ``FlopCounterMode``.

    Matmuls, convolutions and attention are counted (2 per multiply-add); elementwise ops are not, as is
    usual for MFU.
    """
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return int(counter.get_total_flops())


def matmul_peak(device: torch.device | str, n: int, iters: int, dtype: torch.dtype = torch.bfloat16) -> float:
    """Measured FLOP/s of a square ``n x n`` matmul loop in ``dtype`` on ``device`` (median of ``iters``).

    Args:
        device: Where to measure.
        n: Matrix side (large enough to be compute-bound: ~1024 on CPU, ~8192 on an H100).
        iters: Timed matmuls.
        dtype: Element type (bf16: the peak that bf16 autocast training can reach).
    """
    a = torch.randn(n, n, device=device).to(dtype)
    b = torch.randn(n, n, device=device).to(dtype)
    out = torch.empty(n, n, device=device, dtype=dtype)
    seconds = median_time(lambda: torch.mm(a, b, out=out), iters=iters, warmup=2, device=device)
    return 2 * n**3 / seconds
