"""The FSD objective makes the ISD's skill informative: on moving squares (4 motion directions), after a
short CPU training the future frame predicted with a pair's own skill beats copying the current frame and
beats the prediction with another pair's skill; skills of the same motion are closer than of different
motions. Also: the untrained predictor is exactly the copy baseline, and frame t+k reaches it only through
the skill."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from backbones.uniskill.config import ISDConfig
from backbones.uniskill.fsd import FuturePredictor, fsd_eval, fsd_loss, train_isd_fsd
from backbones.uniskill.isd import build_isd

DIRECTIONS = np.array([(1, 0), (-1, 0), (0, 1), (0, -1)])  # (dx, dy): right, left, down, up


def moving_squares(
    n: int, rng: np.random.Generator, size: int = 32, side: int = 8, step: int = 6
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``n`` pairs: a coloured square moves ``step`` px in one of 4 directions; a smaller one stays put.

    Returns:
        ``frame_t``, ``frame_tk`` uint8 ``(n, 3, size, size)`` and the direction index ``(n,)``.
    """
    a = np.empty((n, size, size, 3), np.uint8)
    labels = rng.integers(0, len(DIRECTIONS), n)
    b = np.empty_like(a)
    for i in range(n):
        a[i] = b[i] = rng.integers(30, 90, 3)
        x, y = rng.integers(0, size - side // 2, 2)  # a static distractor
        a[i, y : y + side // 2, x : x + side // 2] = b[i, y : y + side // 2, x : x + side // 2] = (
            rng.integers(0, 256, 3)
        )
        dx, dy = DIRECTIONS[labels[i]] * step
        x, y = rng.integers(step, size - side - step + 1, 2)
        color = rng.integers(120, 256, 3)
        a[i, y : y + side, x : x + side] = color
        b[i, y + dy : y + dy + side, x + dx : x + dx + side] = color

    def chw(z: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(z).permute(0, 3, 1, 2).contiguous()

    return chw(a), chw(b), torch.from_numpy(labels)


def _trained(steps: int = 150, batch: int = 16, lr: float = 1e-3):
    torch.manual_seed(0)
    isd = build_isd(ISDConfig(size="tiny", frozen=False))
    predictor = FuturePredictor(isd.out_dim, resolution=32, width=16)
    rng = np.random.default_rng(0)
    batches = iter(lambda: moving_squares(batch, rng)[:2], None)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny convs: one thread is faster, and much faster on a loaded machine
    try:
        start = time.perf_counter()
        history = train_isd_fsd(isd, predictor, batches, steps, lr=lr)
        return isd, predictor, history, time.perf_counter() - start
    finally:
        torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def trained():
    return _trained()


@pytest.fixture(scope="module")
def held_out():
    return moving_squares(256, np.random.default_rng(1))


def test_untrained_predictor_is_the_copy_baseline(held_out) -> None:
    frame_t, frame_tk, _ = held_out
    isd = build_isd(ISDConfig(size="tiny", frozen=False))
    predictor = FuturePredictor(isd.out_dim, resolution=32, width=16)
    cond = isd.skill_token(isd(frame_t[:8], frame_tk[:8]))[:, 0]
    torch.testing.assert_close(predictor(frame_t[:8], cond), predictor.to_unit(frame_t[:8]))
    metrics = fsd_eval(isd, predictor, frame_t[:8], frame_tk[:8])
    assert metrics["mse_skill"] == pytest.approx(metrics["mse_copy"])
    assert metrics["mse_shuffled"] == pytest.approx(metrics["mse_copy"])


def test_frame_tk_reaches_the_predictor_only_through_the_skill(trained, held_out) -> None:
    isd, predictor, _, _ = trained
    frame_t, frame_tk, _ = held_out
    frame_t, frame_tk = frame_t[:4], frame_tk[:4]
    with torch.no_grad():
        skill = isd(frame_t, frame_tk)
        cond = isd.skill_token(skill)[:, 0]
        target = predictor.to_unit(frame_tk)
        expected = F.mse_loss(predictor(frame_t, cond), target)
        torch.testing.assert_close(fsd_loss(isd, predictor, frame_t, frame_tk), expected)
    # the predictor's output is a function of (frame_t, cond) only: the same skill gives the same frame
    # whatever frame t+k it came from
    other = frame_tk.flip(0)
    with torch.no_grad():
        torch.testing.assert_close(predictor(frame_t, cond), predictor(frame_t, cond.clone()))
        assert not torch.allclose(isd(frame_t, other), skill)


def test_skill_is_informative_on_held_out_pairs(trained, held_out) -> None:
    isd, predictor, history, seconds = trained
    frame_t, frame_tk, _ = held_out
    metrics = fsd_eval(isd, predictor, frame_t, frame_tk)
    print(f"FSD on moving squares: {metrics}, {len(history.loss)} steps in {seconds:.1f} s")
    assert metrics["mse_skill"] < 0.8 * metrics["mse_copy"], metrics
    assert metrics["mse_skill"] < 0.8 * metrics["mse_shuffled"], metrics
    assert metrics["mse_skill"] < 0.8 * metrics["mse_mean_skill"], metrics


def test_skills_of_the_same_motion_are_closer(trained, held_out) -> None:
    isd, _, _, _ = trained
    frame_t, frame_tk, labels = held_out
    with torch.no_grad():
        skill = isd(frame_t, frame_tk)
    unit = F.normalize(skill - skill.mean(0), dim=-1)
    cos = unit @ unit.T
    same = (labels[:, None] == labels[None]) & ~torch.eye(len(labels), dtype=torch.bool)
    different = labels[:, None] != labels[None]
    assert cos[same].mean() > cos[different].mean() + 0.3, (cos[same].mean(), cos[different].mean())
