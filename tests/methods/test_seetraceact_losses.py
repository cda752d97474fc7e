"""SeeTraceAct's trace losses against values computed by hand (paper Eqs. 2-4)."""

from __future__ import annotations

import math

import pytest
import torch

from methods.seetraceact.config import SeeTraceActConfig
from methods.seetraceact.losses import masked_l1_loss, trace_losses_2d, validity_bce_loss


def t(x) -> torch.Tensor:
    return torch.tensor(x, dtype=torch.float32)


def test_masked_l1_is_normalized_by_the_valid_count() -> None:
    pred = t([[[0.1, 0.2], [0.5, 0.5], [0.9, 0.9]]])
    target = t([[[0.2, 0.2], [0.5, 0.7], [0.0, 0.0]]])
    # per-point L1: 0.1, 0.2, 1.8; the third point is invalid -> (0.1 + 0.2) / 2
    assert masked_l1_loss(pred, target, t([[1, 1, 0]])).item() == pytest.approx(0.15)
    # every point valid -> (0.1 + 0.2 + 1.8) / 3
    assert masked_l1_loss(pred, target, t([[1, 1, 1]])).item() == pytest.approx(0.7)


def test_all_points_invalid_gives_zero_not_nan() -> None:
    pred, target = torch.rand(2, 5, 2), torch.rand(2, 5, 2)
    loss = masked_l1_loss(pred, target, torch.zeros(2, 5))
    assert loss.item() == 0.0


def test_masked_l1_averages_samples_after_per_sample_normalization() -> None:
    pred = t([[[0.4, 0.0], [9.0, 9.0]], [[0.1, 0.1], [0.2, 0.0]]])
    target = torch.zeros(2, 2, 2)
    # sample 0: only point 0 valid -> 0.4; sample 1: both valid -> (0.2 + 0.2) / 2 = 0.2; batch mean 0.3
    assert masked_l1_loss(pred, target, t([[1, 0], [1, 1]])).item() == pytest.approx(0.3)


def test_validity_bce_by_hand() -> None:
    logits, valid = t([[0.0, math.log(3.0)]]), t([[1.0, 0.0]])
    expected = (math.log(2.0) + -math.log(0.25)) / 2  # BCE(0.5, 1) and BCE(0.75, 0)
    assert validity_bce_loss(logits, valid).item() == pytest.approx(expected, rel=1e-6)


def _two_views():
    # B=1, N=2 points, V=2 views; indexing [b, n, v, xy]. View 0: both points valid. View 1: point 1
    # off-screen (its target lies outside [0, 1]).
    pred = t([[[[0.1, 0.1], [0.5, 0.5]], [[0.3, 0.3], [0.9, 0.9]]]])
    target = t([[[[0.2, 0.1], [0.5, 0.5]], [[0.3, 0.5], [-0.4, 1.7]]]])
    valid = t([[[1, 1], [1, 0]]])
    logits = t([[[0.0, 0.0], [0.0, 0.0]]])
    return pred, target, valid, logits


def test_off_screen_points_excluded_from_reg_counted_in_valid_and_views_averaged() -> None:
    pred, target, valid, logits = _two_views()
    out = trace_losses_2d(pred, target, valid, logits)
    reg_view0 = (0.1 + 0.2) / 2  # point 0: |0.1-0.2| + 0; point 1: 0 + |0.3-0.5|
    reg_view1 = 0.0 / 1  # only point 0 is valid, and it is exact
    assert out["trace_reg"].item() == pytest.approx((reg_view0 + reg_view1) / 2)
    assert out["trace_valid"].item() == pytest.approx(math.log(2.0))  # all logits 0: BCE = ln 2 everywhere

    # Moving the off-screen point's prediction does not change L_reg; its logit does change L_valid.
    pred2 = pred.clone()
    pred2[0, 1, 1] = t([0.0, 0.0])
    assert trace_losses_2d(pred2, target, valid, logits)["trace_reg"].item() == pytest.approx(
        out["trace_reg"].item()
    )
    logits2 = logits.clone()
    logits2[0, 1, 1] = -5.0  # confidently invalid, and it is invalid -> lower L_valid
    assert trace_losses_2d(pred, target, valid, logits2)["trace_valid"] < out["trace_valid"]


def test_one_view_entirely_invalid_contributes_zero_regression_and_full_validity() -> None:
    pred, target = torch.full((1, 3, 2, 2), 0.5), torch.full((1, 3, 2, 2), 0.25)
    valid = t([[[1, 0], [1, 0], [1, 0]]])  # view 1 never sees the end effector
    logits = torch.zeros(1, 3, 2)
    out = trace_losses_2d(pred, target, valid, logits)
    # view 0: each point |0.25|+|0.25| = 0.5 -> L_reg 0.5; view 1: no valid point -> 0; averaged: 0.25
    assert out["trace_reg"].item() == pytest.approx(0.25)
    assert out["trace_valid"].item() == pytest.approx(math.log(2.0))


def test_clipped_variant_regresses_every_point_against_clipped_targets() -> None:
    pred, target, valid, _ = _two_views()
    out = trace_losses_2d(pred, target, valid, None, "clipped")
    assert set(out) == {"trace_reg"}
    # view 0 as before: (0.1 + 0.2) / 2; view 1: point 0 exact, point 1 target clipped to (0, 1):
    # |0.9 - 0| + |0.9 - 1| = 1.0 -> (0 + 1.0) / 2
    assert out["trace_reg"].item() == pytest.approx(((0.1 + 0.2) / 2 + 0.5) / 2)


def test_without_validity_head_the_default_regresses_unclipped_targets_in_front_of_the_camera() -> None:
    pred, target, valid, _ = _two_views()
    out = trace_losses_2d(pred, target, valid, None)  # the paper's reading is the default
    assert set(out) == {"trace_reg"}
    # view 1, point 1 is off-screen but in front (target (-0.4, 1.7), unclipped):
    # |0.9 + 0.4| + |0.9 - 1.7| = 1.3 + 0.8 = 2.1 -> view 1: (0 + 2.1) / 2
    assert out["trace_reg"].item() == pytest.approx(((0.1 + 0.2) / 2 + 2.1 / 2) / 2)
    # a behind-camera label (invalid, divided by DEPTH_EPS: far beyond the image) and an invalid label
    # inside the image (only possible behind the camera) are not regressed: view 1 keeps point 0 only
    for behind in ([3.0e4, -2.0e4], [0.4, 0.6]):
        far = target.clone()
        far[0, 1, 1] = t(behind)
        out = trace_losses_2d(pred, far, valid, None)
        assert out["trace_reg"].item() == pytest.approx(((0.1 + 0.2) / 2 + 0.0) / 2)
    assert SeeTraceActConfig().no_validity_targets == "in_front"


def test_defaults_follow_the_paper() -> None:
    cfg = SeeTraceActConfig()
    assert (cfg.video_encoder, cfg.num_frames, cfg.num_video_tokens) == ("vjepa2", 64, 32)
    assert (cfg.trace, cfg.validity_head) == ("2d", True)
    assert (cfg.lambda_trace, cfg.lambda_valid, cfg.num_trace_points, cfg.trace_stride) == (0.2, 1.0, 5, 5)
    assert cfg.trace_offsets == (5, 10, 15, 20, 25)
    # the paper's frozen V-JEPA 2 ViT-L has no default weights path (local copies only): flagged as random
    assert (cfg.encoder_size, cfg.encoder_pretrained) == ("vitl", None)
    assert cfg.random_frozen_encoders() == ["encoder_pretrained (V-JEPA 2 ViT-L)"]
    weighted = SeeTraceActConfig(encoder_pretrained="/models/vjepa2-vitl-fpc64-256")
    assert weighted.random_frozen_encoders() == []
    assert SeeTraceActConfig(video_encoder="siglip").random_frozen_encoders() == []  # the backbone's SigLIP
