"""The shared SDPA entry point: fp32 on CPU for short low-precision attention, unchanged otherwise."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

import backbones.attention as attention
from backbones.gr00t_n15.dims import PRESETS
from backbones.gr00t_n15.vlm import EagleModel


def _qkv(length: int, dtype: torch.dtype, requires_grad: bool = False) -> list[torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    return [
        torch.randn(2, 4, length, 16, generator=generator).to(dtype).requires_grad_(requires_grad)
        for _ in range(3)
    ]


def test_upcast_policy() -> None:
    short = torch.zeros(1, 1, 64, 8, dtype=torch.bfloat16)
    long = torch.zeros(1, 1, 300, 8, dtype=torch.bfloat16)
    assert attention.upcasts(short, short)
    assert not attention.upcasts(long, long)  # 300^2 > CPU_UPCAST_MAX_SCORES
    assert not attention.upcasts(short.float(), short.float())  # fp32 outside autocast: nothing to do
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert attention.upcasts(short.float(), short.float())  # autocast would compute it in bf16


@pytest.mark.parametrize("masked", [False, True])
def test_upcast_matches_fp32_reference_in_value_and_gradient(masked: bool) -> None:
    q, k, v = _qkv(24, torch.bfloat16, requires_grad=True)
    mask = torch.rand(2, 1, 24, 24, generator=torch.Generator().manual_seed(1)) > 0.3
    mask |= torch.eye(24, dtype=torch.bool)  # every query sees at least itself
    mask = mask if masked else None
    out = attention.scaled_dot_product_attention(q, k, v, attn_mask=mask)
    assert out.dtype == torch.bfloat16
    reference = F.scaled_dot_product_attention(q.float(), k.float(), v.float(), attn_mask=mask)
    torch.testing.assert_close(out.float(), reference, atol=1e-2, rtol=0)  # one bf16 rounding
    out.float().square().sum().backward()
    reference_q = q.detach().float().requires_grad_(True)
    F.scaled_dot_product_attention(
        reference_q, k.detach().float(), v.detach().float(), attn_mask=mask
    ).square().sum().backward()
    torch.testing.assert_close(q.grad.float(), reference_q.grad, atol=5e-2, rtol=5e-2)


def test_under_autocast_returns_autocast_dtype_and_runs_without_autocast(monkeypatch) -> None:
    seen: list[tuple[torch.dtype, bool]] = []
    original = F.scaled_dot_product_attention

    def spy(query, key, value, **kwargs):
        seen.append((query.dtype, torch.is_autocast_enabled("cpu")))
        return original(query, key, value, **kwargs)

    monkeypatch.setattr(attention.F, "scaled_dot_product_attention", spy)
    q, k, v = _qkv(16, torch.float32)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = attention.scaled_dot_product_attention(q, k, v)
    assert out.dtype == torch.bfloat16  # what autocast's own SDPA would have returned
    assert seen == [(torch.float32, False)]  # computed in fp32, autocast off inside


def test_long_sequences_and_fp32_call_sdpa_unchanged() -> None:
    q, k, v = _qkv(300, torch.bfloat16)
    out = attention.scaled_dot_product_attention(q, k, v)
    assert torch.equal(out, F.scaled_dot_product_attention(q, k, v))
    q, k, v = _qkv(16, torch.float32)
    out = attention.scaled_dot_product_attention(q, k, v)
    assert torch.equal(out, F.scaled_dot_product_attention(q, k, v))


def test_transformers_models_use_the_registered_wrapper_and_match_eager() -> None:
    dims = PRESETS["tiny"]
    torch.manual_seed(0)
    sdpa = EagleModel(dims, "sdpa").eval()
    eager = EagleModel(dims, "eager").eval()
    eager.load_state_dict(sdpa.state_dict())
    assert sdpa.language_model.model.config._attn_implementation == attention.TRANSFORMERS_SDPA
    assert sdpa.vision_model.config._attn_implementation == attention.TRANSFORMERS_SDPA
    embeds = torch.randn(2, 10, dims.llm_hidden)
    mask = torch.ones(2, 10, dtype=torch.bool)
    mask[1, :3] = False  # left padding
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        got = sdpa.run_llm(embeds, mask)
        want = eager.run_llm(embeds, mask)
    torch.testing.assert_close(got.float(), want.float(), atol=5e-2, rtol=5e-2)
