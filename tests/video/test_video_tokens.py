"""The shared demo-video-tokens component and the checkpoints written before it existed."""

from __future__ import annotations

import pytest
import torch

from backbones.video.config import VideoEncoderConfig
from backbones.video.encoders import build_demo_encoder
from backbones.video.perceiver import PerceiverResampler
from backbones.video.tokens import DemoVideoTokens
from framework.core import DEMO_FEATURES, DEMO_FRAMES, DEMO_VIDEO_TOKENS, METHODS
from tests.helpers import build_tiny_policy

TINY = VideoEncoderConfig(size="tiny", num_frames=8)


def _frames(b: int = 2, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (b, 8, 3, 32, 32), dtype=torch.uint8, generator=g)


@pytest.fixture(scope="module")
def component() -> DemoVideoTokens:
    torch.manual_seed(0)
    return DemoVideoTokens(build_demo_encoder(TINY), width=48, num_tokens=4, depth=1, heads=2, head_dim=8)


def test_tokens_are_the_resampled_encoder_features(component) -> None:
    frames = _frames()
    features = component.encoder(frames)  # (2, 16, 64), the tiny V-JEPA 2's N and C
    independent = PerceiverResampler.forward(component.resampler, features)  # the resampler alone
    tokens = component(frames=frames)
    assert tokens.shape == (2, 4, 48)
    torch.testing.assert_close(tokens, independent)
    torch.testing.assert_close(component(features), independent)
    torch.testing.assert_close(component.from_batch({DEMO_FRAMES: frames}), independent)
    # cached features win over frames (the data pipeline gives one or the other)
    both = {DEMO_FEATURES: features, DEMO_FRAMES: frames * 0}
    torch.testing.assert_close(component.from_batch(both), independent)


def test_rows_after_the_video_tokens_are_not_resampled(component) -> None:
    features = component.encoder(_frames())
    labels = torch.full((2, 5, 64), 7.0)  # e.g. ViVLA's LAQ label rows appended to the cached features
    torch.testing.assert_close(component(torch.cat([features, labels], dim=1)), component(features))
    with pytest.raises(ValueError, match=r"\(B, >= 16, C\)"):
        component(features[:, :15])
    with pytest.raises(ValueError, match="neither"):
        component()


def test_prepared_tokens_are_used_at_inference_only(component) -> None:
    features = component.encoder(_frames())
    prepared = component.prepare(torch.cat([features, torch.zeros(2, 3, 64)], dim=1))
    assert prepared[DEMO_FEATURES].shape == (2, 16, 64)
    torch.testing.assert_close(prepared[DEMO_VIDEO_TOKENS], component(features))
    sentinel = torch.full((2, 4, 48), 3.0)
    batch = {DEMO_FEATURES: features, DEMO_VIDEO_TOKENS: sentinel}
    assert component.hook_tokens(batch, training=False) is sentinel
    torch.testing.assert_close(component.hook_tokens(batch, training=True), component(features))


# the module names of the demo encoder and the resampler before the component existed (release <= eb2b560)
OLD_NAMES = {"demo_tokens.encoder.": "demo_encoder.", "demo_tokens.resampler.": "resampler."}


@pytest.mark.parametrize("name", ["seetraceact", "vid2robot", "vivla"])
def test_methods_share_the_component_and_load_old_checkpoints(name: str, tiny_datasets, tmp_path) -> None:
    method = {"type": name, **METHODS.get(name).tiny_overrides}
    policy, _, _ = build_tiny_policy(tiny_datasets, tmp_path, method, picks=(0,))
    assert isinstance(policy.method.demo_tokens, DemoVideoTokens)
    assert policy.method.cacheable_demo_encoder() is policy.method.demo_tokens.encoder
    new = {k: v.clone() for k, v in policy.state_dict().items()}
    old = {}
    for key, value in new.items():
        for current, before in OLD_NAMES.items():
            key = key.replace(f"method.{current}", f"method.{before}")
        old[key] = value.clone() + 1.0 if value.is_floating_point() else value.clone()
    assert any(k.startswith("method.demo_encoder.") for k in old)
    assert any(k.startswith("method.resampler.") for k in old)
    policy.load_state_dict(old)  # strict: every old key is renamed, none is missing
    for key, value in policy.state_dict().items():
        if value.is_floating_point():
            torch.testing.assert_close(value, new[key] + 1.0, msg=key)


def test_a_method_without_renames_keeps_strict_loading(tiny_datasets, tmp_path) -> None:
    policy, _, _ = build_tiny_policy(tiny_datasets, tmp_path, {"type": "no_demo"}, picks=(0,))
    state = dict(policy.state_dict())
    state["method.resampler.extra"] = torch.zeros(1)
    with pytest.raises(RuntimeError, match="Unexpected key"):
        policy.load_state_dict(state)
