"""SeeTraceAct behaviour: inference independent of the trace decoder, the demo encoded once, cached vs
uncached features, each ablation changing exactly what it claims, and the trace loss falling."""

from __future__ import annotations

import json

import numpy as np
import torch

from framework.config.loader import load_experiment
from framework.inference import PolicyRunner
from framework.training.loop import train
from methods.seetraceact.config import SeeTraceActConfig
from tests.helpers import build_tiny_policy, write_experiment

TINY_METHOD = {"type": "seetraceact", **SeeTraceActConfig.tiny_overrides}


def _sta_overrides(tmp_path, **fields: object) -> list[str]:
    """``--set`` values turning a ``write_experiment`` file into a tiny SeeTraceAct run."""
    method = {**TINY_METHOD, **fields}
    return [f"method.{k}={v}" for k, v in method.items()] + [f"data.demo_cache_dir={tmp_path / 'cache'}"]


def _build(datasets, tmp_path, cache: bool = True, **method):
    return build_tiny_policy(datasets, tmp_path, {**TINY_METHOD, **method}, cache=cache, picks=(0, 0.5, 1.0))


def _infer(batch):
    return {
        k: v for k, v in batch.items() if not k.startswith("trace") and k not in ("actions", "action_is_pad")
    }


def test_inference_does_not_depend_on_the_trace_decoder(tiny_datasets, tmp_path) -> None:
    policy, batch, _ = _build(tiny_datasets, tmp_path)
    policy.eval()
    before = policy.predict_actions(_infer(batch), generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        for p in policy.method.trace_decoder.parameters():
            p.add_(torch.randn_like(p))
    after = policy.predict_actions(_infer(batch), generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(before, after, rtol=0, atol=0)


def test_cached_and_uncached_demo_features_give_the_same_actions(tiny_datasets, tmp_path) -> None:
    cached, batch_c, _ = _build(tiny_datasets, tmp_path, cache=True)
    uncached, batch_u, _ = _build(tiny_datasets, tmp_path, cache=False)
    assert "demo_features" in batch_c and "demo_frames" not in batch_c
    assert "demo_frames" in batch_u and "demo_features" not in batch_u
    uncached.load_state_dict(cached.state_dict())
    cached.eval(), uncached.eval()
    a = cached.predict_actions(_infer(batch_c), generator=torch.Generator().manual_seed(1))
    b = uncached.predict_actions(_infer(batch_u), generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


def test_demo_encoder_runs_once_per_demonstration_in_a_rollout(tiny_datasets, tmp_path) -> None:
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=1, warmup_steps=0, checkpoint_every=1)
    (run,) = load_experiment(exp, _sta_overrides(tmp_path))
    train(run, tmp_path / "run", progress=False)
    runner = PolicyRunner.from_run(tmp_path / "run")
    calls, resampled = [], []
    runner.policy.method.demo_tokens.encoder.register_forward_hook(lambda *_: calls.append(1))
    runner.policy.method.demo_tokens.resampler.register_forward_hook(lambda *_: resampled.append(1))
    rng = np.random.default_rng(0)
    demo = rng.integers(0, 255, (4, 3, 32, 32), dtype=np.uint8)
    images = rng.integers(0, 255, (3, 3, 32, 32), dtype=np.uint8)
    runner.reset("pick the red block", demo)
    chunks = [runner.predict_chunk(images, np.zeros(8, dtype=np.float32)) for _ in range(5)]
    assert len(calls) == 1, f"demo encoder ran {len(calls)} times for one demonstration"
    assert len(resampled) == 1, f"video tokens resampled {len(resampled)} times for one demo"
    runner.reset("pick the red block", demo)
    runner.predict_chunk(images, np.zeros(8, dtype=np.float32))
    assert len(calls) == 2 and len(resampled) == 2 and all(c.shape == (16, 7) for c in chunks)


def _param_names(policy) -> set[str]:
    return {n for n, _ in policy.method.named_parameters()}


def test_each_ablation_changes_exactly_what_it_claims(tiny_datasets, tmp_path) -> None:
    full, batch, _ = _build(tiny_datasets, tmp_path)
    full_terms = set(full(batch).terms)
    assert full_terms == {"act", "trace_reg", "trace_valid"}
    full_params = _param_names(full)

    # w/o validity head: no validity parameters, only the regression term.
    no_valid, batch_nv, _ = _build(tiny_datasets, tmp_path, validity_head=False)
    assert set(no_valid(batch_nv).terms) == {"act", "trace_reg"}
    assert full_params - _param_names(no_valid) == {
        "trace_decoder.validity.weight",
        "trace_decoder.validity.bias",
    }
    assert _param_names(no_valid) <= full_params

    # w/o trace supervision: no decoder, no trace term; the query tokens stay (z still feeds the expert).
    no_trace, batch_nt, _ = _build(tiny_datasets, tmp_path, trace="none")
    assert set(no_trace(batch_nt).terms) == {"act"}
    assert {n for n in full_params - _param_names(no_trace)} == {
        n for n in full_params if n.startswith("trace_decoder.")
    }
    assert no_trace.method.queries.shape == full.method.queries.shape
    assert not any(k.startswith("trace") for k in batch_nt)

    # w/ 3D trace supervision: one 3-D point per query, normalized targets, its own term.
    three_d, batch_3d, data_3d = _build(tiny_datasets, tmp_path, trace="3d")
    assert set(three_d(batch_3d).terms) == {"act", "trace_3d"}
    assert three_d.method.trace_decoder.regression.out_features == 3
    assert three_d.method.trace_decoder.validity is None
    assert batch_3d["trace_eef"].shape == (3, 5, 3) and batch_3d["trace_eef"].abs().max() <= 1.0 + 1e-6
    assert "observation.eef_pos" in data_3d.normalizer

    # w/o action-aware video encoder: SigLIP features through the same resampler; nothing else changes.
    siglip, batch_s, _ = _build(tiny_datasets, tmp_path, video_encoder="siglip")
    assert type(siglip.method.demo_tokens.encoder).__name__ != type(full.method.demo_tokens.encoder).__name__
    assert set(siglip(batch_s).terms) == full_terms
    same_outside_encoder = {n for n in full_params if not n.startswith("demo_tokens.")}
    assert same_outside_encoder == {n for n in _param_names(siglip) if not n.startswith("demo_tokens.")}


def test_short_cpu_run_halves_the_trace_loss(tiny_datasets, tmp_path) -> None:
    exp = write_experiment(
        tmp_path / "exp.yaml",
        tiny_datasets,
        steps=300,  # 200 gave 0.735 -> 0.393 after the official prompt and image resize (issue 17)
        log_every=20,
        checkpoint_every=1000,
        lr=1e-3,
        batch_size=8,
    )
    (run,) = load_experiment(exp, _sta_overrides(tmp_path))
    train(run, tmp_path / "run", progress=False)
    records = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    first, last = records[0], records[-1]
    assert {"loss/act", "loss/trace_reg", "loss/trace_valid"} <= set(first)
    trace_first = first["loss/trace_reg"] + first["loss/trace_valid"]
    trace_last = last["loss/trace_reg"] + last["loss/trace_valid"]
    assert trace_last <= trace_first / 2, f"trace loss {trace_first:.3f} -> {trace_last:.3f}"


def test_rollout_reads_the_training_demo_cache(tiny_datasets, tmp_path) -> None:
    from framework.data.lerobot_v3 import LeRobotV3Dataset

    cache = tmp_path / "cache"
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=1, warmup_steps=0, checkpoint_every=1)
    (run,) = load_experiment(exp, [*_sta_overrides(tmp_path), f"data.demo_cache_dir={cache}"])
    train(run, tmp_path / "run", progress=False)  # encodes every training demo into the cache

    runner = PolicyRunner.from_run(tmp_path / "run", demo_cache_dir=cache)
    calls: list[int] = []
    runner.policy.method.demo_tokens.encoder.register_forward_hook(lambda *_: calls.append(1))
    demo_root = tiny_datasets[1]
    demo = LeRobotV3Dataset(demo_root)
    camera = demo.camera_keys[0]  # the training pipeline's default demo camera
    idx = np.round(np.linspace(0, demo.episode(0).length - 1, 4)).astype(int)  # training's frame sampling
    frames = demo.read_frames(camera, 0, idx).transpose(0, 3, 1, 2)
    runner.reset("task", frames, demo_episode=(demo_root, 0, camera))
    assert calls == [], "a demo encoded for training must come from the cache"
    cached = runner._demo["demo_features"]

    # A demo the cache has not seen is encoded once, stored, and then read back.
    fresh_cache = tmp_path / "fresh"
    runner.demo_cache_dir = fresh_cache
    runner.reset("task", frames, demo_episode=(demo_root, 0, camera))
    runner.reset("task", frames, demo_episode=(demo_root, 0, camera))
    assert calls == [1]
    torch.testing.assert_close(runner._demo["demo_features"], cached)
