"""Resampling recorded streams onto the dataset's fixed frame rate.

**The rule.** Every mapped stream (a camera topic, one joint, a pose field, ...) is a sequence of messages
with log times (ns). The episode starts at ``t0 = max(first log time of each stream)`` and ends at
``t_end = min(last log time of each stream)``: the span in which every stream has data. Output frame k
is at ``t_k = t0 + round(k * 1e9 / fps)`` for every ``t_k <= t_end``, and takes from every stream **the
latest message at or before t_k** (zero-order hold; a message exactly at t_k is taken). Frame k's
dataset timestamp is ``k / fps`` (LeRobot's rule). Nothing is interpolated: images are real frames and
joint values are values the robot reported.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

NS = 1_000_000_000  # nanoseconds per second


def episode_ticks(streams: Mapping[str, np.ndarray], fps: int) -> np.ndarray:
    """The output frame times of an episode.

    Args:
        streams: ``{stream name: sorted int64 log times (N,)}``, each non-empty.
        fps: Dataset frame rate.

    Returns:
        int64 ``(T,)`` tick times, ns (T >= 1).

    Raises:
        ValueError: The streams do not overlap (the message lists each stream's span).
    """
    t0 = max(int(t[0]) for t in streams.values())
    t_end = min(int(t[-1]) for t in streams.values())
    if t_end < t0:
        spans = ", ".join(f"{k} [{t[0] / NS:.3f} s, {t[-1] / NS:.3f} s]" for k, t in streams.items())
        raise ValueError(f"the streams never all have data at once: {spans}")
    count = (t_end - t0) * fps // NS + 1
    ticks = t0 + np.round(np.arange(count, dtype=np.float64) * NS / fps).astype(np.int64)
    return ticks[ticks <= t_end]


def hold_indices(times: np.ndarray, ticks: np.ndarray) -> np.ndarray:
    """Zero-order hold: for each tick, the index of the latest time at or before it.

    Args:
        times: int64 ``(N,)`` sorted message times; ``times[0] <= ticks[0]``.
        ticks: int64 ``(T,)`` output times.

    Returns:
        int64 ``(T,)`` indices into ``times``.
    """
    idx = np.searchsorted(times, ticks, side="right") - 1
    if len(idx) and idx[0] < 0:
        raise ValueError("a tick lies before the stream's first message")
    return idx.astype(np.int64)
