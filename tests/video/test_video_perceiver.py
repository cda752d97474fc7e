"""Perceiver Resampler: shapes, masking, the full-scale token count, gradients."""

from __future__ import annotations

import time

import pytest
import torch
from torch import nn

from backbones.video.perceiver import PerceiverResampler


def _resampler(**kw) -> PerceiverResampler:
    torch.manual_seed(0)
    args = dict(in_dim=48, out_dim=40, num_latents=8, depth=2, heads=2, head_dim=16, max_tokens=256)
    return PerceiverResampler(**{**args, **kw}).eval()


def test_shapes_and_default_width():
    model = _resampler()
    assert model.width == 48 and isinstance(model.proj_in, nn.Identity)
    out = model(torch.randn(3, 100, 48))
    assert out.shape == (3, 8, 40) and torch.isfinite(out).all()
    wide = _resampler(width=64)
    assert isinstance(wide.proj_in, nn.Linear) and wide(torch.randn(2, 10, 48)).shape == (2, 8, 40)
    assert len(model.layers) == 2


def test_masked_tokens_do_not_change_the_output():
    model = _resampler()
    x = torch.randn(2, 60, 48)
    mask = torch.ones(2, 60, dtype=torch.bool)
    mask[0, 40:] = False
    mask[1, ::3] = False
    out = model(x, mask)
    garbage = x.clone()
    garbage[~mask] = torch.randn(int((~mask).sum()), 48) * 1e4
    garbage[0, 50] = float("nan")
    torch.testing.assert_close(model(garbage, mask), out)
    # a prefix mask equals running on the real tokens only (same positional embeddings)
    torch.testing.assert_close(model(x[:1, :40]), out[:1], atol=1e-5, rtol=1e-5)
    # and the masked tokens would have mattered
    assert (model(x) - out).abs().max() > 1e-3


def test_fully_masked_sample_is_finite():
    model = _resampler()
    out = model(torch.randn(2, 20, 48), torch.zeros(2, 20, dtype=torch.bool))
    assert torch.isfinite(out).all()


def test_token_order_matters_through_the_positional_embedding():
    model = _resampler()
    x = torch.randn(1, 30, 48)
    assert (model(x) - model(x.flip(1))).abs().max() > 1e-3


def test_full_scale_token_count_runs():
    model = _resampler(in_dim=32, out_dim=64, num_latents=32, max_tokens=8192)
    x = torch.randn(2, 8192, 32)
    start = time.perf_counter()
    with torch.no_grad():
        out = model(x, torch.rand(2, 8192) > 0.1)
    assert out.shape == (2, 32, 64) and torch.isfinite(out).all()
    assert time.perf_counter() - start < 10


def test_gradients_reach_latents_positions_and_projections():
    model = _resampler().train()
    model(torch.randn(2, 30, 48)).pow(2).mean().backward()
    for name in ("latents", "pos_embed", "proj_out.weight", "layers.0.0.to_kv.weight", "layers.1.1.3.weight"):
        grad = dict(model.named_parameters())[name].grad
        assert grad is not None and grad.abs().sum() > 0, name


def test_bad_inputs():
    model = _resampler()
    with pytest.raises(ValueError, match="max_tokens"):
        model(torch.randn(1, 300, 48))
    with pytest.raises(ValueError, match="in_dim"):
        model(torch.randn(1, 10, 47))
    with pytest.raises(ValueError, match="mask"):
        model(torch.randn(1, 10, 48), torch.ones(1, 9, dtype=torch.bool))
