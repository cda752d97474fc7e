"""The linear probe of demo features (framework/results/demo_features.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from framework.core.errors import InvalidInputError
from framework.core.registry import METHODS
from framework.results.demo_features import RIDGE_GRID, demo_representations, ridge_probe
from tests.helpers import build_tiny_policy


def _coded(n: int, width: int, shift: float, rng: np.random.Generator) -> tuple[np.ndarray, list[str]]:
    """``n`` noise rows of ``width`` features; the label moves the first 5 by ``+-shift``."""
    labels = ["pink" if i % 2 else "blue" for i in range(n)]
    x = rng.normal(size=(n, width))
    x[:, :5] += np.array([shift if y == "pink" else -shift for y in labels])[:, None]
    return x, labels


def test_a_linearly_coded_target_is_found_among_many_noise_features() -> None:
    rng = np.random.default_rng(0)
    train_x, train_y = _coded(40, 200, 2.0, rng)
    test_x, test_y = _coded(100, 200, 2.0, rng)
    fit = ridge_probe(train_x, train_y, test_x, test_y)
    # 5 features at +-2 sigma: class means 4 sqrt(5) ~ 9 sigma apart; the estimated mean difference of
    # 20 + 20 demos carries noise of norm sqrt(200 * (1/20 + 1/20)) ~ 4.5 sigma over the 200 features
    assert fit.accuracy >= 0.9 and fit.tests == 100 and fit.correct == round(100 * fit.accuracy)


def test_features_without_the_target_stay_at_chance() -> None:
    rng = np.random.default_rng(1)
    train_x, train_y = _coded(40, 500, 0.0, rng)
    test_x, test_y = _coded(400, 500, 0.0, rng)
    fit = ridge_probe(train_x, train_y, test_x, test_y)
    assert 0.42 <= fit.accuracy <= 0.58  # 400 fair coin flips: 0.5 +- 4 standard deviations
    low, high = fit.interval
    assert low < 0.5 < high


def test_leave_one_out_accuracy_equals_explicit_refits() -> None:
    """The hat-matrix shortcut against refitting the dual ridge without each training demo in turn."""
    rng = np.random.default_rng(2)
    x, y = _coded(24, 60, 0.4, rng)
    fit = ridge_probe(x, y, x[:2], y[:2])
    labels = sorted(set(y))
    a = (x - x.mean(0)) / x.std(0)  # the probe's scaling (its centering is redone without demo i below)
    t = np.eye(2)[[labels.index(v) for v in y]]
    scale = np.mean(np.sum(a * a, axis=1))
    best = 0.0
    for strength in RIDGE_GRID:
        right = 0
        for i in range(len(a)):
            keep = np.arange(len(a)) != i
            mean, t_mean = a[keep].mean(0), t[keep].mean(0)  # the intercept of the fit without demo i
            ak = a[keep] - mean
            alpha = np.linalg.solve(ak @ ak.T + strength * scale * np.eye(len(ak)), t[keep] - t_mean)
            right += int(np.argmax(t_mean + (a[i] - mean) @ ak.T @ alpha) == labels.index(y[i]))
        best = max(best, right / len(a))
    assert fit.loo_accuracy == pytest.approx(best)


def test_bad_probe_input_is_refused_with_what_was_expected() -> None:
    x = np.zeros((4, 3))
    with pytest.raises(InvalidInputError, match=">= 2 targets"):
        ridge_probe(x, ["a"] * 4, x, ["a"] * 4)
    with pytest.raises(InvalidInputError, match=r"\['c'\] have no training demo"):
        ridge_probe(x, ["a", "b", "a", "b"], x[:1], ["c"])


@pytest.mark.parametrize("name", METHODS.names())
def test_every_demo_method_has_probe_representations(name: str, tiny_datasets, tmp_path) -> None:
    """Both representations per demo, different for two episodes' demos; for the video-token methods the
    encoder representation is the demo-feature cache's entry (written by the data layer, another path)."""
    method_section = {"type": name, **METHODS.get(name).tiny_overrides}
    policy, batch, _ = build_tiny_policy(tiny_datasets, tmp_path, method_section, cache=False, picks=(0, 1.0))
    method = policy.method.eval()
    frames = batch.get("demo_frames", batch.get("demo_pair"))
    if frames is None:
        pytest.skip(f"{name} reads no demo video")
    reps = demo_representations(method, frames)
    assert set(reps) == {"encoder", "tokens"}
    for level, rep in reps.items():
        assert rep.ndim == 2 and rep.shape[0] == 2 and np.isfinite(rep).all(), level
        assert not np.allclose(rep[0], rep[1]), f"{name}: two demos gave one {level} representation"
    if "demo_frames" in batch:
        _, cached_batch, _ = build_tiny_policy(tiny_datasets, tmp_path, method_section, picks=(0, 1.0))
        cached = cached_batch["demo_features"][:, : method.demo_tokens.num_feature_tokens]
        close = {"rtol": 1e-2, "atol": 1e-2}  # the cache keeps float16
        np.testing.assert_allclose(reps["encoder"], cached.flatten(1).double().numpy(), **close)
        with torch.no_grad():
            tokens = method.demo_tokens(cached_batch["demo_features"])
        np.testing.assert_allclose(reps["tokens"], tokens.flatten(1).double().numpy(), **close)
