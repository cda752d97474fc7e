"""Timing and memory probes shared by the benches: median wall time, percentiles, peak RSS / CUDA memory."""

from __future__ import annotations

import contextlib
import resource
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

_CLEAR_REFS = Path("/proc/self/clear_refs")
_STATUS = Path("/proc/self/status")


def synchronize(device: torch.device | str) -> None:
    """Wait for queued CUDA work on ``device`` (no-op on CPU)."""
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize(device)


def median_time(fn: Callable[[], object], iters: int, warmup: int, device: torch.device | str) -> float:
    """Median seconds of ``fn()`` over ``iters`` calls after ``warmup`` untimed calls.

    Args:
        fn: The work to time.
        iters: Timed calls (>= 1).
        warmup: Untimed calls first (compilation, allocator and cache warm-up).
        device: Synchronized around each call so that CUDA work is counted.

    Returns:
        The median duration in seconds.
    """
    for _ in range(warmup):
        fn()
    synchronize(device)
    times = []
    for _ in range(max(1, iters)):
        start = time.perf_counter()
        fn()
        synchronize(device)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def interleaved_times(
    fns: dict[str, Callable[[], object]], iters: int, warmup: int, device: torch.device | str
) -> dict[str, float]:
    """Median seconds of each of ``fns``, timed in rounds (one call of each per round).

    Interleaving makes the ratios between variants robust to a machine whose load changes over the run.

    Args:
        fns: Variants by name.
        iters: Timed rounds (>= 1).
        warmup: Untimed rounds first.
        device: Synchronized around each call.

    Returns:
        ``{name: median seconds}``.
    """
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(max(1, iters)):
        for name, fn in fns.items():
            synchronize(device)
            start = time.perf_counter()
            fn()
            synchronize(device)
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(values) for name, values in times.items()}


def interleaved_rounds(
    fns: dict[str, Callable[[], list[float]]], iters: int, warmup: int
) -> dict[str, list[float]]:
    """Durations that each of ``fns`` measures itself, collected in rounds (one call of each per round).

    For variants timed where the work happens (e.g. a client in another process reporting its own
    request times), so that a round can hold several timed calls and percentiles can be taken.

    Args:
        fns: Variants by name; each call runs one round's work and returns its durations in seconds.
        iters: Timed rounds (>= 1).
        warmup: Untimed rounds first (their durations are dropped).

    Returns:
        ``{name: every duration of the timed rounds, in order}``.
    """
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(max(1, iters)):
        for name, fn in fns.items():
            samples[name].extend(fn())
    return samples


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q``-th percentile (0-100) of ``values``, linearly interpolated (numpy's default)."""
    return float(np.percentile(np.asarray(values, dtype=np.float64), q))


def reset_peak_memory(device: torch.device | str) -> None:
    """Restart the peak-memory high-water marks (CUDA allocator; RSS through ``/proc/self/clear_refs``)."""
    if torch.device(device).type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    with contextlib.suppress(OSError):  # "5" resets VmHWM to the current RSS (Linux >= 4.0)
        _CLEAR_REFS.write_text("5")


def peak_rss_mib() -> float:
    """Resident-set high-water mark of this process in MiB (``VmHWM``; ``ru_maxrss`` where no /proc)."""
    try:
        for line in _STATUS.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def peak_memory(device: torch.device | str) -> dict[str, float]:
    """Peak memory since :func:`reset_peak_memory`: ``rss_mib`` and, on CUDA, ``cuda_max_allocated_mib``."""
    out = {"rss_mib": peak_rss_mib()}
    if torch.device(device).type == "cuda":
        out["cuda_max_allocated_mib"] = torch.cuda.max_memory_allocated(device) / 2**20
    return out


def ratio(numerator: float | None, denominator: float | None) -> float | None:
    """``numerator / denominator``, or None when either is missing or the denominator is zero."""
    if numerator is None or not denominator:
        return None
    return numerator / denominator
