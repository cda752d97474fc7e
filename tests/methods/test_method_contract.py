"""Contract tests run over every registered method (built-in and installed plugins)."""

from __future__ import annotations

import io

import pytest
import torch
from safetensors.torch import load, save

from framework.core.keys import DEMO_VIDEO_TOKENS
from framework.core.method import Method, MethodConfig
from framework.core.registry import METHODS
from framework.inference.precision import to_inference_dtype
from framework.policy import ACTION_LOSS
from tests.helpers import build_tiny_policy


def _attributes(method: Method) -> dict[str, int]:
    """The identity of every entry of the module's ``__dict__`` (plain attributes and torch's registries)."""
    return {key: id(value) for key, value in vars(method).items()}


def _batch(method_name: str, datasets, tmp_path) -> tuple:
    method = {"type": method_name, **METHODS.get(method_name).tiny_overrides}
    return build_tiny_policy(datasets, tmp_path, method, picks=(0, 1.0))


@pytest.mark.parametrize("name", METHODS.names())
def test_method_contract(name: str, tiny_datasets, tmp_path) -> None:
    config_class = METHODS.get(name)
    assert issubclass(config_class, MethodConfig)
    assert config_class.__doc__, f"{name}: the config class needs a docstring (shown by `dcvla methods`)"
    policy, batch, data = _batch(name, tiny_datasets, tmp_path)
    method = policy.method
    assert isinstance(method, Method) and type(method).config_class is config_class

    # Training: finite loss with the action term, gradients reach every trainable method parameter.
    policy.train()
    # No state kept on the module between its hooks: what auxiliary_losses needs from hook_inputs travels
    # in the HookInputs context, so hook_inputs sets no attribute.
    attributes = _attributes(method)
    method.hook_inputs(batch, training=True)
    assert _attributes(method) == attributes, f"{name}: hook_inputs stored state on the module"
    out = policy(batch, generator=torch.Generator().manual_seed(0))
    assert ACTION_LOSS in out.terms and torch.isfinite(out.total)
    assert all(torch.isfinite(v) and v.ndim == 0 for v in out.terms.values())
    out.total.backward()
    for pname, param in method.named_parameters():
        if param.requires_grad:
            assert param.grad is not None and torch.isfinite(param.grad).all(), f"{name}: no grad for {pname}"

    # Inference: one action chunk, training-only modules never called, training-only keys not needed.
    called: list[str] = []
    handles = [
        getattr(method, m).register_forward_hook(lambda *_, m=m: called.append(m))
        for m in type(method).training_only_modules
    ]
    requirements = method.data_requirements()
    infer = {
        k: v for k, v in batch.items() if k not in {"actions", "action_is_pad", *requirements.training_only}
    }
    policy.eval()
    actions = policy.predict_actions(infer, generator=torch.Generator().manual_seed(1))
    for handle in handles:
        handle.remove()
    assert actions.shape == (2, 16, data.action_dim) and torch.isfinite(actions).all()
    assert not called, f"{name}: training-only modules ran at inference: {called}"

    # Per-episode demo entries (what rollouts compute once in BatchedPolicy.start) give the same chunk.
    with torch.no_grad():
        if "demo_features" in infer:
            prepared = method.prepare_demo_features(infer["demo_features"])
        elif "demo_frames" in infer:
            prepared = method.prepare_demo(infer["demo_frames"])
        else:
            prepared = {}
    if DEMO_VIDEO_TOKENS in prepared:
        with torch.no_grad():
            once = method.hook_inputs({**infer, **prepared}, training=False).video_tokens
            every_chunk = method.hook_inputs(infer, training=False).video_tokens
        torch.testing.assert_close(once, every_chunk)
        generator = torch.Generator().manual_seed(1)
        with_prepared = policy.predict_actions({**infer, **prepared}, generator=generator)
        torch.testing.assert_close(with_prepared, actions)

    # Save/load: the state dict round-trips through safetensors and reproduces the actions.
    blob = save({k: v.contiguous() for k, v in policy.state_dict().items()})
    fresh, _, _ = _batch(name, tiny_datasets, tmp_path)
    fresh.load_state_dict(load(io.BytesIO(blob).getvalue()))
    fresh.eval()
    again = fresh.predict_actions(infer, generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(again, actions)

    # bf16 weights (framework.inference.precision, as GR00T N1.5 is deployed): finite actions close to fp32's.
    to_inference_dtype(fresh)
    low = fresh.predict_actions(infer, generator=torch.Generator().manual_seed(1))
    assert all(p.dtype == torch.bfloat16 for p in fresh.parameters()) and torch.isfinite(low).all()
    scale = actions.abs().max()
    assert (low.float() - actions).abs().max() <= 0.05 * scale, f"{name}: bf16 weights moved the actions"


DEMO_KEYS = ("demo_frames", "demo_features", "demo_pair")  # the batch entries that carry the demo


@pytest.mark.parametrize("name", METHODS.names())
def test_a_method_that_declares_a_demo_acts_on_it(name: str, tiny_datasets, tmp_path) -> None:
    """The cheap demo-use probe: after a few training steps, two samples' demos swapped (same states, same
    noise) change the actions of every method that reads a demo, and of no other."""
    policy, batch, _ = _batch(name, tiny_datasets, tmp_path)
    requirements = policy.method.data_requirements()
    reads_demo = requirements.demo is not None or requirements.demo_pair is not None
    optimizer = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-3)
    policy.train()
    for step in range(3):
        optimizer.zero_grad()
        policy(batch, generator=torch.Generator().manual_seed(step)).total.backward()
        optimizer.step()
    policy.eval()
    infer = {
        k: v for k, v in batch.items() if k not in {"actions", "action_is_pad", *requirements.training_only}
    }
    swapped = {k: v.flip(0) if k in DEMO_KEYS else v for k, v in infer.items()}  # sample 0 gets 1's demo
    assert reads_demo == any(k in infer for k in DEMO_KEYS), f"{name}: demo request and batch disagree"
    with torch.no_grad():
        right = policy.predict_actions(infer, generator=torch.Generator().manual_seed(1))
        other = policy.predict_actions(swapped, generator=torch.Generator().manual_seed(1))
    change = (right - other).abs().max().item()
    if reads_demo:
        assert change > 1e-4 * right.abs().max().item(), (
            f"{name}: swapping the demos left the actions as they were"
        )
    else:
        assert change == 0.0
