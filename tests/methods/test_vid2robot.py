"""Vid2Robot behaviour: the sigmoid contrastive loss by hand, VVCL on/off, the attention pool, the frozen
text encoder (and its local-directory round trip), inference without the contrastive heads, a short run."""

from __future__ import annotations

import json
import math

import torch

from framework.config.loader import load_experiment
from framework.training.loop import train
from methods.vid2robot.config import Vid2RobotConfig
from methods.vid2robot.heads import AttentionPool, ContrastiveHead
from methods.vid2robot.losses import same_value_positives, sigmoid_contrastive_loss
from tests.helpers import build_tiny_policy, write_experiment

TINY_METHOD = {"type": "vid2robot", **Vid2RobotConfig.tiny_overrides}
ROBOT_KEYS = {"robot_frames", "robot_features"}


def _build(datasets, tmp_path, cache: bool = True, **method):
    return build_tiny_policy(
        datasets, tmp_path, {**TINY_METHOD, **method}, cache=cache, picks=(0, 1, 0.5, 1.0)
    )


def _infer(batch):
    drop = {"actions", "action_is_pad", *ROBOT_KEYS}
    return {k: v for k, v in batch.items() if k not in drop}


def test_sigmoid_contrastive_loss_by_hand() -> None:
    z1 = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    z2 = torch.tensor([[0.6, 0.8], [0.0, 1.0]])
    scale, bias = torch.tensor(math.log(2.0)), torch.tensor(-1.0)  # tau = 2, b = -1
    # logits = 2 * z1 z2^T - 1 = [[0.2, -1], [0.6, 1]]; y = 2I - 1
    log_sig = lambda x: -math.log1p(math.exp(-x))  # noqa: E731
    expected = -(log_sig(0.2) + log_sig(1.0) + log_sig(-0.6) + log_sig(1.0)) / 2
    loss = sigmoid_contrastive_loss(z1, z2, scale, bias)
    assert abs(loss.item() - expected) < 1e-6
    # every pair positive: y = +1 everywhere (the off-diagonal logits -1, 0.6 now count as positives)
    everything = torch.ones(2, 2, dtype=torch.bool)
    expected_all = -(log_sig(0.2) + log_sig(-1.0) + log_sig(0.6) + log_sig(1.0)) / 2
    assert abs(sigmoid_contrastive_loss(z1, z2, scale, bias, everything).item() - expected_all) < 1e-6
    # gradients reach the temperature and the bias
    scale.requires_grad_(True), bias.requires_grad_(True)
    sigmoid_contrastive_loss(z1, z2, scale, bias).backward()
    assert scale.grad is not None and bias.grad is not None and bias.grad.abs() > 0


def test_positive_masks() -> None:
    assert same_value_positives(["a", "b", "a"]).tolist() == [
        [True, False, True],
        [False, True, False],
        [True, False, True],
    ]
    assert same_value_positives(torch.tensor([3, 3, 1])).tolist() == [
        [True, True, False],
        [True, True, False],
        [False, False, True],
    ]


def test_attention_pool_and_head_shapes() -> None:
    tokens = torch.randn(3, 7, 64)
    assert AttentionPool(64, 4)(tokens).shape == (3, 64)
    embedding = ContrastiveHead(64, 16, 4)(tokens)
    assert embedding.shape == (3, 16)
    torch.testing.assert_close(embedding.norm(dim=-1), torch.ones(3))


def test_contrastive_init_is_siglip(tiny_datasets, tmp_path) -> None:
    policy, _, _ = _build(tiny_datasets, tmp_path)
    for loss in (policy.method.contrastive.vvcl, policy.method.contrastive.vtcl):
        assert abs(loss.logit_scale.exp().item() - 10.0) < 1e-5 and loss.logit_bias.item() == -10.0


def test_vvcl_on_reads_the_robot_video_and_off_does_not(tiny_datasets, tmp_path) -> None:
    on, batch_on, _ = _build(tiny_datasets, tmp_path)
    requirements = on.method.data_requirements()
    assert requirements.robot_video is not None and set(requirements.training_only) == ROBOT_KEYS
    assert "robot_features" in batch_on and "demo_features" in batch_on  # both from the feature cache
    assert batch_on["robot_features"].shape == batch_on["demo_features"].shape
    assert set(on(batch_on).terms) == {"act", "vvcl", "vtcl"}

    # Uncached: frames of the robot episode's own first camera, encoded to the cached features.
    uncached, batch_u, data_u = _build(tiny_datasets, tmp_path, cache=False)
    assert batch_u["robot_frames"].dtype == torch.uint8 and batch_u["robot_frames"].shape[1:3] == (4, 3)
    with torch.no_grad():
        online = uncached.method.demo_tokens.encoder(batch_u["robot_frames"])
    torch.testing.assert_close(online, batch_on["robot_features"], rtol=1e-2, atol=1e-2)
    assert data_u.samples.robot_camera == data_u.cameras[0]

    off, batch_off, _ = _build(tiny_datasets, tmp_path, vvcl=False)
    requirements = off.method.data_requirements()
    assert requirements.robot_video is None and not ROBOT_KEYS & set(requirements.training_only)
    assert not ROBOT_KEYS & set(batch_off)
    assert set(off(batch_off).terms) == {"act", "vtcl"}
    assert off.method.contrastive.vv_head is None and off.method.contrastive.vvcl is None
    assert not any(".vv" in n for n, _ in off.method.named_parameters())


def test_text_encoder_is_frozen_memoized_and_loads_from_a_local_dir(tiny_datasets, tmp_path) -> None:
    from backbones.text.siglip import FrozenTextEncoder

    policy, batch, _ = _build(tiny_datasets, tmp_path)
    encoder = policy.method.text_encoder
    policy.train()
    assert not encoder.training and not encoder.model.training
    assert not any(p.requires_grad for p in encoder.parameters())
    out = policy(batch)
    out.total.backward()
    assert all(p.grad is None for p in encoder.parameters())

    calls: list[int] = []
    encoder.model.register_forward_hook(lambda *_: calls.append(1))
    texts = ["put the cube in the bowl", "open the drawer", "put the cube in the bowl"]
    first = encoder(texts)
    again = encoder(texts[:2])
    assert calls == [1] and first.shape == (3, encoder.out_dim)  # each distinct text encoded once
    torch.testing.assert_close(again, first[:2])

    local = tmp_path / "siglip_text"
    encoder.model.save_pretrained(local)
    encoder.tokenizer.save_pretrained(local)
    loaded = FrozenTextEncoder(str(local))
    assert not any(p.requires_grad for p in loaded.parameters()) and not loaded.model.training
    torch.testing.assert_close(loaded(texts), first)


def test_inference_never_runs_the_contrastive_heads_or_the_text_encoder(tiny_datasets, tmp_path) -> None:
    policy, batch, _ = _build(tiny_datasets, tmp_path)
    method = policy.method
    called: list[str] = []
    for name, module in [*method.contrastive.named_modules(), ("text", method.text_encoder.model)]:
        module.register_forward_hook(lambda *_, n=name: called.append(n))
    policy.eval()
    before = policy.predict_actions(_infer(batch), generator=torch.Generator().manual_seed(0))
    assert not called, f"ran at inference: {called}"
    with torch.no_grad():
        for p in method.contrastive.parameters():
            p.add_(torch.randn_like(p))
    after = policy.predict_actions(_infer(batch), generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(before, after, rtol=0, atol=0)


def test_short_cpu_run_logs_every_term(tiny_datasets, tmp_path) -> None:
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=4, log_every=1, checkpoint_every=100)
    sets = [f"method.{k}={v}" for k, v in TINY_METHOD.items()] + [f"data.demo_cache_dir={tmp_path / 'c'}"]
    (run,) = load_experiment(exp, sets)
    train(run, tmp_path / "run", progress=False)
    records = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    records = [r for r in records if "loss/act" in r]
    assert records and all({"loss/act", "loss/vvcl", "loss/vtcl"} <= set(r) for r in records)
    assert all(math.isfinite(r[k]) for r in records for k in ("loss/act", "loss/vvcl", "loss/vtcl"))
