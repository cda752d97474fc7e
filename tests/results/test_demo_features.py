"""The linear probe of demo features (framework/results/demo_features.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from framework.core.errors import InvalidInputError
from framework.core.registry import METHODS
from framework.results.demo_features import (
    RIDGE_GRID,
    demo_representations,
    ridge_probe,
    ridge_where_probe,
)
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


def _layouts(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` layouts of two candidates drawn in one 20 x 10 cm region, and which one each demo acts on."""
    candidates = rng.uniform((-0.2, -0.3), (0.0, -0.2), size=(n, 2, 2))
    return candidates, rng.integers(0, 2, size=n)


def _showing(candidates: np.ndarray, truth: np.ndarray, width: int, rng: np.random.Generator) -> np.ndarray:
    """Unit-noise features; the first 20 add 100 x the acted candidate's x (10 of them) and y (10)."""
    x = rng.normal(size=(len(truth), width))
    x[:, :20] += 100.0 * np.repeat(candidates[np.arange(len(truth)), truth], 10, axis=1)
    return x


def test_the_where_probe_finds_the_acted_position_and_stays_at_chance_without_it() -> None:
    rng = np.random.default_rng(3)
    train_c, train_t = _layouts(40, rng)
    test_c, test_t = _layouts(200, rng)
    train_x, test_x = _showing(train_c, train_t, 100, rng), _showing(test_c, test_t, 100, rng)
    shown = ridge_where_probe(train_x, train_c, train_t, test_x, test_c, test_t)
    # each coordinate is in 10 features with noise 1 cm each (~3 mm averaged), the two candidates lie ~8 cm
    # apart on average (a pair closer than ~1 cm is ~1% of layouts); 80 noise features and 40 demos
    # spoil the fit a little: seeds 0-9 gave 96.5-98% (test) and >= 95% (leave-one-out)
    assert shown.accuracy >= 0.9 and shown.loo_accuracy >= 0.9
    # features that do not depend on the acted candidate at all
    blind = ridge_where_probe(
        rng.normal(size=(40, 100)), train_c, train_t, rng.normal(size=(400, 100)), *_layouts(400, rng)
    )
    assert 0.42 <= blind.accuracy <= 0.58  # 400 fair coin flips: 0.5 +- 4 standard deviations


def test_where_probe_input_with_other_shapes_is_refused() -> None:
    rng = np.random.default_rng(4)
    c, t = _layouts(6, rng)
    x = rng.normal(size=(6, 3))
    with pytest.raises(InvalidInputError, match=">= 2 candidates"):
        ridge_where_probe(x, c[:, :1], t * 0, x, c[:, :1], t * 0)
    with pytest.raises(InvalidInputError, match="candidate shapes differ"):
        ridge_where_probe(x, c, t, x, rng.normal(size=(6, 3, 2)), t)


def test_the_pixel_representation_is_the_block_mean_of_uniformly_spaced_frames() -> None:
    """Against numpy: 32 frames of 112 px -> frames 0, 2, ..., 31 (np.linspace rounded), 7 x 7 block means."""
    frames = torch.randint(0, 256, (2, 32, 3, 112, 112), dtype=torch.uint8)
    reps = demo_representations(_Table(torch.zeros(2, 3, 64)), frames)  # the pixels do not depend on it
    picked = frames.numpy()[:, np.round(np.linspace(0, 31, 16)).astype(int)].astype(np.float64) / 255.0
    blocks = picked.reshape(2, 16, 3, 16, 7, 16, 7).mean(axis=(4, 6))
    np.testing.assert_allclose(reps["pixels"], blocks.reshape(2, -1), rtol=1e-5, atol=1e-6)


def test_a_skill_tables_per_step_tokens_are_its_rows_at_the_demo_fractions() -> None:
    """Rows round(P / 100 * (L - 1)) of an L = 9 table: 0, 2, 4, 6 (worked by hand); and the pooled mean."""
    table = torch.arange(2 * 9 * 64, dtype=torch.float32).reshape(2, 9, 64)
    reps = demo_representations(_Table(table), torch.zeros(2, 9, 3, 16, 16, dtype=torch.uint8))
    for name, row in {"token@0%": 0, "token@25%": 2, "token@50%": 4, "token@75%": 6}.items():
        np.testing.assert_array_equal(reps[name], table[:, row].numpy())
    np.testing.assert_allclose(reps["tokens"], table.numpy().mean(axis=1))


class _Table(torch.nn.Module):
    """A method whose skill table is given (whatever the frames); identity projection and norm."""

    def __init__(self, table: torch.Tensor) -> None:
        super().__init__()
        self.table = table

    def skill_table(self, frames: torch.Tensor) -> torch.Tensor:
        return self.table

    def proj(self, skills: torch.Tensor) -> torch.Tensor:
        return skills

    def norm(self, x: torch.Tensor) -> torch.Tensor:
        return x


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
    steps = {"token@0%", "token@25%", "token@50%", "token@75%"}
    per_step = steps if hasattr(method, "skill_table") else set()
    assert set(reps) == {"pixels", "encoder", "tokens"} | per_step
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
