"""Feature statistics in lerobot's format (``meta/stats.json`` and the ``stats/*`` episode columns).

Each feature gets ``min``, ``max``, ``mean``, ``std``, ``count`` and the quantiles ``q01``, ``q10``,
``q50``, ``q90``, ``q99``. Vector features (N, D) give per-dimension arrays (D,); image/video features
give per-channel arrays of shape (3, 1, 1) on pixel values scaled to [0, 1]; ``count`` is ``[N]``.

How the numbers are made (the same rules lerobot v3.0 follows, so our files read like its files):

- Quantiles of one episode come from a histogram of 5000 equal bins per dimension spanning
  ``[min - 1e-10, max + 1e-10]``: the quantile q is the point where the cumulative count reaches
  ``q * N``, linearly interpolated inside its bin (the first edge when the first bin already reaches it).
  With fewer than 2 samples every quantile equals the mean.
- Images: an episode's frames are subsampled (all frames up to 100, then ``N**0.75`` of them, at most
  10 000, evenly spaced) and frames of 300 pixels or more are strided down to about 150 pixels.
- Aggregation over episodes: min of mins, max of maxes, count-weighted mean, pooled variance
  (``sum(n_i * (var_i + (mean_i - mean)**2)) / sum(n_i)``) and, for quantiles, the count-weighted
  mean of the episode quantiles (an approximation lerobot also uses; it is not the quantile of the
  pooled data).

Known differences from lerobot's numbers: we compute means and standard deviations in float64, whereas
lerobot accumulates float32 features in float32 and image moments in uint8 (whose squares overflow, which
makes its per-episode image ``std`` too small). State/action statistics therefore agree with lerobot's to
about 1e-3 relative for ``std`` and far closer for the rest; image ``std`` values are correct here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # the quantiles lerobot stores
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)  # "q01", "q10", ...
STAT_KEYS = ("min", "max", "mean", "std", "count", *QUANTILE_KEYS)  # every stat of a feature
NUM_BINS = 5000  # histogram bins per dimension for the quantiles
_EDGE_PAD = 1e-10  # the histogram spans [min - pad, max + pad]

Stats = dict[str, np.ndarray]  # one feature: stat name -> array


def _quantiles_from_histogram(hist: np.ndarray, lo: np.ndarray, hi: np.ndarray, n: int) -> np.ndarray:
    """Interpolated quantiles (Q, D) from per-dimension histograms (D, NUM_BINS) over [lo, hi]."""
    d = hist.shape[0]
    width = (hi - lo) / NUM_BINS
    cumsum = np.cumsum(hist, axis=1)
    out = np.empty((len(QUANTILES), d))
    cols = np.arange(d)
    for qi, q in enumerate(QUANTILES):
        target = q * n
        k = (cumsum < target).sum(axis=1)  # first bin whose cumulative count reaches the target
        inner = np.clip(k, 1, NUM_BINS - 1)
        before = cumsum[cols, inner - 1]
        in_bin = cumsum[cols, inner] - before
        fraction = np.where(in_bin > 0, (target - before) / np.maximum(in_bin, 1), 0.0)
        value = lo + (inner + fraction) * width
        value = np.where(k == 0, lo, value)
        out[qi] = np.where(k >= NUM_BINS, hi, value)
    return out


def _bin_index(values: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    width = (hi - lo) / NUM_BINS
    return np.clip(np.floor((values - lo) / width).astype(np.int64), 0, NUM_BINS - 1)


def histogram_quantiles(values: np.ndarray) -> np.ndarray:
    """Quantiles ``QUANTILES`` of each column from a 5000-bin histogram (lerobot's estimator).

    Args:
        values: float array (N, D).

    Returns:
        float64 array (len(QUANTILES), D).
    """
    values = np.asarray(values, dtype=np.float64)
    n, d = values.shape
    lo = values.min(axis=0) - _EDGE_PAD
    hi = values.max(axis=0) + _EDGE_PAD
    flat = (_bin_index(values, lo, hi) + np.arange(d) * NUM_BINS).reshape(-1)
    hist = np.bincount(flat, minlength=d * NUM_BINS).reshape(d, NUM_BINS)
    return _quantiles_from_histogram(hist, lo, hi, n)


def _stats_of_columns(columns: np.ndarray, count: int) -> Stats:
    """Stats of (N, D) columns; min/max keep the input dtype, the rest is float64."""
    as_float = columns.astype(np.float64)
    stats: Stats = {
        "min": columns.min(axis=0),
        "max": columns.max(axis=0),
        "mean": as_float.mean(axis=0),
        "std": as_float.std(axis=0),
        "count": np.array([count], dtype=np.int64),
    }
    if len(columns) < 2:
        quantiles = np.repeat(stats["mean"][None], len(QUANTILES), axis=0)
    else:
        quantiles = histogram_quantiles(as_float)
    for key, value in zip(QUANTILE_KEYS, quantiles, strict=True):
        stats[key] = value
    return stats


def feature_stats(values: np.ndarray) -> Stats:
    """Statistics of one numeric feature over one episode.

    Args:
        values: array (N,) or (N, D), any numeric dtype.

    Returns:
        Stats with arrays of shape (D,) ((1,) for a scalar feature); ``count`` is ``[N]``.
    """
    values = np.asarray(values)
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or len(values) == 0:
        raise ValueError(f"expected a non-empty (N,) or (N, D) array, got shape {values.shape}")
    return _stats_of_columns(values, len(values))


def sample_frame_indices(num_frames: int) -> np.ndarray:
    """Frames used for image statistics: all up to 100, then ``num_frames**0.75`` (at most 10 000).

    Args:
        num_frames: Frames in the episode.

    Returns:
        int64 array (K,) of evenly spaced frame indices.
    """
    low = min(num_frames, 100)
    num = max(low, min(int(num_frames**0.75), 10_000))
    return np.round(np.linspace(0, num_frames - 1, num)).astype(np.int64)


def image_stats(frames: np.ndarray, subsample: bool = True) -> Stats:
    """Per-channel statistics of RGB frames, on values scaled to [0, 1].

    Computed exactly from per-channel counts of the 256 pixel values (fast for uint8 frames); the
    quantiles follow the same 5000-bin histogram rule as :func:`histogram_quantiles`.

    Args:
        frames: uint8 array (N, H, W, 3).
        subsample: Pick frames with :func:`sample_frame_indices` first (False: ``frames`` are already
            the sampled frames).

    Returns:
        Stats with arrays of shape (3, 1, 1); ``count`` is the number of frames used.
    """
    frames = np.asarray(frames)
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) == 0:
        raise ValueError(f"expected non-empty uint8 frames (N, H, W, 3), got {frames.dtype} {frames.shape}")
    if subsample:
        frames = frames[sample_frame_indices(len(frames))]
    height, width = frames.shape[1:3]
    if max(height, width) >= 300:
        step = int(max(height, width) / 150)
        frames = frames[:, ::step, ::step]
    pixels = frames.reshape(-1, 3)
    counts = np.stack([np.bincount(pixels[:, c], minlength=256) for c in range(3)]).astype(np.float64)
    levels = np.arange(256) / 255.0
    n = pixels.shape[0]
    present = counts > 0
    lo_v = np.array([levels[np.flatnonzero(p)[0]] for p in present])
    hi_v = np.array([levels[np.flatnonzero(p)[-1]] for p in present])
    mean = counts @ levels / n
    std = np.sqrt(np.maximum(counts @ levels**2 / n - mean**2, 0.0))
    lo, hi = lo_v - _EDGE_PAD, hi_v + _EDGE_PAD
    bins = _bin_index(np.broadcast_to(levels, (3, 256)).T, lo, hi).T  # (3, 256): bin of each level
    hist = np.zeros((3, NUM_BINS))
    for c in range(3):
        np.add.at(hist[c], bins[c], counts[c])
    quantiles = _quantiles_from_histogram(hist, lo, hi, n)
    stats: Stats = {"min": lo_v, "max": hi_v, "mean": mean, "std": std, "count": np.array([len(frames)])}
    for key, value in zip(QUANTILE_KEYS, quantiles, strict=True):
        stats[key] = value
    return {k: v if k == "count" else v.reshape(3, 1, 1) for k, v in stats.items()}


def aggregate_stats(per_episode: Sequence[Mapping[str, Stats]]) -> dict[str, Stats]:
    """Combine per-episode statistics into dataset statistics.

    Args:
        per_episode: One ``{feature: stats}`` dict per episode (features may differ; each feature is
            aggregated over the episodes that have it).

    Returns:
        ``{feature: stats}`` with the shapes of the inputs.
    """
    keys: list[str] = []
    for episode in per_episode:
        keys.extend(k for k in episode if k not in keys)
    out: dict[str, Stats] = {}
    for key in keys:
        items = [episode[key] for episode in per_episode if key in episode]
        counts = np.array([int(np.asarray(s["count"]).reshape(-1)[0]) for s in items], dtype=np.float64)
        total = counts.sum()
        means = np.stack([np.asarray(s["mean"], dtype=np.float64) for s in items])
        variances = np.stack([np.asarray(s["std"], dtype=np.float64) ** 2 for s in items])
        weights = counts.reshape(-1, *([1] * (means.ndim - 1)))
        mean = (means * weights).sum(axis=0) / total
        variance = ((variances + (means - mean) ** 2) * weights).sum(axis=0) / total
        agg: Stats = {
            "min": np.min(np.stack([np.asarray(s["min"]) for s in items]), axis=0),
            "max": np.max(np.stack([np.asarray(s["max"]) for s in items]), axis=0),
            "mean": mean,
            "std": np.sqrt(variance),
            "count": np.array([int(total)], dtype=np.int64),
        }
        for q in QUANTILE_KEYS:
            if all(q in s for s in items):
                values = np.stack([np.asarray(s[q], dtype=np.float64) for s in items])
                agg[q] = (values * weights).sum(axis=0) / total
        out[key] = agg
    return out


def stats_to_json(stats: Mapping[str, Mapping[str, np.ndarray]]) -> dict:
    """Nested lists for ``json.dump`` (the ``meta/stats.json`` layout).

    Args:
        stats: ``{feature: {stat: array}}``.

    Returns:
        ``{feature: {stat: list}}``.
    """
    return {key: {k: np.asarray(v).tolist() for k, v in value.items()} for key, value in stats.items()}


def stats_from_json(data: Mapping[str, Mapping[str, object]]) -> dict[str, Stats]:
    """Arrays from the nested lists of ``meta/stats.json``.

    Args:
        data: ``{feature: {stat: list}}``.

    Returns:
        ``{feature: {stat: np.ndarray}}``.
    """
    return {key: {k: np.asarray(v) for k, v in value.items()} for key, value in data.items()}
