"""Normalizer modes, constant dimensions, numpy/torch and the JSON round trip; stats aggregation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from framework.data.normalize import Normalizer
from framework.data.stats import (
    aggregate_stats,
    feature_stats,
    histogram_quantiles,
    stats_from_json,
    stats_to_json,
)

STATS = {
    "x": {"min": [0.0, -2.0, 5.0], "max": [10.0, 2.0, 5.0], "mean": [5.0, 0.0, 5.0], "std": [2.0, 1.0, 0.0]},
}


@pytest.mark.parametrize("mode", ["min_max", "mean_std", "identity"])
def test_round_trip_numpy_and_torch(mode):
    norm = Normalizer(STATS, {"x": mode})
    x = np.array([[0.0, -2.0, 5.0], [10.0, 2.0, 5.0], [2.5, 1.0, 5.0]], np.float32)
    y = norm.normalize("x", x)
    assert y.dtype == np.float32 and y.shape == x.shape
    np.testing.assert_allclose(norm.unnormalize("x", y), x, atol=1e-5)
    t = torch.from_numpy(x).double()
    yt = norm.normalize("x", t)
    assert isinstance(yt, torch.Tensor) and yt.dtype == torch.float64
    np.testing.assert_allclose(yt.numpy(), y, atol=1e-6)
    np.testing.assert_allclose(norm.unnormalize("x", yt).numpy(), x, atol=1e-6)
    if mode == "min_max":
        np.testing.assert_allclose(y[:2, :2], [[-1, -1], [1, 1]])
        np.testing.assert_array_equal(y[:, 2], 0.0)  # a constant dimension maps to 0 ...
        np.testing.assert_array_equal(norm.unnormalize("x", np.zeros((1, 3)))[:, 2], 5.0)  # ... and back
    if mode == "mean_std":
        np.testing.assert_allclose(y[0, :2], [-2.5, -2.0], rtol=1e-6)
        np.testing.assert_array_equal(y[:, 2], 0.0)
    if mode == "identity":
        np.testing.assert_array_equal(y, x)


def test_to_dict_from_dict_is_json_and_exact():
    norm = Normalizer(STATS, {"x": "min_max", "y": "identity"})
    saved = json.loads(json.dumps(norm.to_dict()))
    again = Normalizer.from_dict(saved)
    x = np.random.default_rng(0).normal(size=(4, 3)).astype(np.float32)
    np.testing.assert_array_equal(again.normalize("x", x), norm.normalize("x", x))
    assert again.modes == {"x": "min_max", "y": "identity"}
    with pytest.raises(ValueError, match="not a saved Normalizer"):
        Normalizer.from_dict({"features": {}})


def test_errors_name_the_feature():
    with pytest.raises(ValueError, match="mode"):
        Normalizer(STATS, {"x": "zscore"})
    with pytest.raises(KeyError, match="'nope'"):
        Normalizer(STATS, {"nope": "min_max"})
    norm = Normalizer(STATS, {"x": "min_max"})
    with pytest.raises(KeyError, match="'y'"):
        norm.normalize("y", np.zeros(3))
    with pytest.raises(ValueError, match="last dimension 3"):
        norm.normalize("x", np.zeros(4))


def test_stats_aggregation_equals_pooled_data():
    rng = np.random.default_rng(1)
    parts = [rng.normal(size=(n, 2)) * (i + 1) + i for i, n in enumerate([5, 17, 40])]
    agg = aggregate_stats([{"f": feature_stats(p)} for p in parts])["f"]
    pooled = np.concatenate(parts)
    np.testing.assert_allclose(agg["mean"], pooled.mean(0))
    np.testing.assert_allclose(agg["std"], pooled.std(0))
    np.testing.assert_allclose(agg["min"], pooled.min(0))
    assert agg["count"].tolist() == [62]
    back = stats_from_json(json.loads(json.dumps(stats_to_json({"f": agg}))))
    np.testing.assert_allclose(back["f"]["q50"], agg["q50"])


def test_histogram_quantiles_close_to_exact():
    values = np.random.default_rng(2).uniform(0, 1, size=(20_000, 1))
    q = histogram_quantiles(values)[:, 0]
    np.testing.assert_allclose(q, np.quantile(values[:, 0], [0.01, 0.1, 0.5, 0.9, 0.99]), atol=1e-3)
    single = feature_stats(np.array([[3.0, 4.0]]))
    np.testing.assert_array_equal(single["q99"], [3.0, 4.0])  # one sample: quantiles are the mean
