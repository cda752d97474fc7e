"""ViVLA behaviour: the LACT cross-entropy by hand, the demo-segment indices, frozen deterministic LAQ
labels (cached == computed, never trained), inference without the LACT head or the LAQ, a short training
run logging every term, and `dcvla pretrain laq` (resume included)."""

from __future__ import annotations

import json
import math

import pytest
import torch
from safetensors.torch import load_file

from backbones.lapa.config import LAQConfig
from framework.cli import main
from framework.config.loader import load_experiment
from framework.data.demo_cache import frame_label_key, read_feature_file
from framework.data.loader import collate
from framework.training.loop import train
from methods.vivla.config import ViVLAConfig
from methods.vivla.method import ROBOT_LABELS, lact_cross_entropy
from tests.helpers import build_tiny_policy, write_experiment

TINY_METHOD = {"type": "vivla", **ViVLAConfig.tiny_overrides}


def _build(datasets, tmp_path, cache: bool = True):
    return build_tiny_policy(datasets, tmp_path, TINY_METHOD, cache=cache, picks=(0, 0.5, 1.0))


def _infer(batch):
    return {k: v for k, v in batch.items() if not k.startswith(ROBOT_LABELS) and not k.startswith("action")}


def _robot_pairs(robot_root, method, batch):
    """``(o_t, o_{min(t+H, T-1)})`` of each batch row, read straight from the dataset (uint8 (B, 3, h, w))."""
    from framework.data.lerobot_v3 import LeRobotV3Dataset

    dataset = LeRobotV3Dataset(robot_root)
    camera, firsts, lasts = method.config.lact_camera, [], []
    for episode, t in zip(batch["episode_index"].tolist(), batch["frame_index"].tolist(), strict=True):
        end = dataset.episode(episode).length - 1
        frames = dataset.read_frames(camera, episode, [t, min(t + method.horizon, end)])
        pair = torch.from_numpy(frames).permute(0, 3, 1, 2).contiguous()
        firsts.append(pair[0])
        lasts.append(pair[1])
    return torch.stack(firsts), torch.stack(lasts)


def test_lact_cross_entropy_by_hand() -> None:
    # position 0: uniform over 3 codes, label 1 -> ln 3; position 1: scores (0, ln 3, 0), label 1 -> ln(5/3)
    logits = torch.tensor([[[[0.0, 0.0, 0.0], [0.0, math.log(3.0), 0.0]]]])  # (B=1, N=1, L=2, K=3)
    codes = torch.tensor([[[1, 1]]])
    expected = 0.5 * (math.log(3.0) + math.log(5.0 / 3.0))  # = ln(5) / 2
    assert abs(lact_cross_entropy(logits, codes).item() - expected) < 1e-6
    # a confident right answer costs ~0, a confident wrong one a lot
    sure = torch.full((1, 1, 2, 3), -20.0)
    sure[..., 1] = 20.0
    assert lact_cross_entropy(sure, codes).item() < 1e-6
    assert lact_cross_entropy(sure, torch.tensor([[[0, 2]]])).item() > 30


def test_segment_boundaries() -> None:
    tiny = ViVLAConfig(num_frames=16)
    assert tiny.segment_boundaries() == (0, 1, 3, 5, 7, 9, 11, 13, 15)
    assert ViVLAConfig().segment_boundaries() == (0, 7, 15, 23, 31, 39, 47, 55, 63)
    assert ViVLAConfig(num_frames=9).segment_boundaries() == tuple(range(9))


def test_segment_codes_pair_the_boundary_frames(tiny_datasets, tmp_path) -> None:
    policy, _, _ = _build(tiny_datasets, tmp_path)
    encoder = policy.method.demo_encoder
    frames = torch.arange(16, dtype=torch.uint8).reshape(1, 16, 1, 1, 1).expand(2, 16, 3, 8, 8).contiguous()
    seen = []

    def fake_encode(first, last):
        seen.append((first[:, 0, 0, 0].tolist(), last[:, 0, 0, 0].tolist()))
        return torch.zeros(first.shape[0], 4, dtype=torch.long), None

    encoder.laq.encode = fake_encode
    codes = encoder.segment_codes(frames)
    assert codes.shape == (2, 8, 4)
    b = ViVLAConfig(num_frames=16).segment_boundaries()
    assert seen == [(list(b[:-1]) * 2, list(b[1:]) * 2)]


def test_labels_are_frozen_deterministic_and_cached_equal_computed(tiny_datasets, tmp_path) -> None:
    cached, batch_c, _ = _build(tiny_datasets, tmp_path, cache=True)
    uncached, batch_u, _ = _build(tiny_datasets, tmp_path, cache=False)
    assert batch_c["demo_features"].shape[1] == cached.method.demo_encoder.video.num_tokens + 8
    assert batch_c[ROBOT_LABELS].shape == (3, 4, 1) and batch_c[ROBOT_LABELS].dtype == torch.float32
    uncached.load_state_dict(cached.state_dict())
    demo_c, robot_c = cached.method.lact_labels(batch_c)
    demo_u, robot_u = uncached.method.lact_labels(batch_u)
    again_demo, again_robot = cached.method.lact_labels(batch_c)
    assert demo_c.shape == (3, 8, 4) and robot_c.shape == (3, 4) and demo_c.dtype == torch.long
    assert int(demo_c.min()) >= 0 and int(demo_c.max()) < 8
    assert torch.equal(demo_c, demo_u) and torch.equal(robot_c, robot_u)
    assert torch.equal(demo_c, again_demo) and torch.equal(robot_c, again_robot)
    # under mixed precision the LAQ still runs in float32 (autocast off), so labels match the cache's;
    # it runs on the demo frames only (the robot labels are precomputed rows)
    laq_u, autocast_seen = uncached.method.laq, []
    encode = laq_u.encode
    laq_u.encode = lambda *a: autocast_seen.append(torch.is_autocast_enabled("cpu")) or encode(*a)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        mixed_demo, mixed_robot = uncached.method.lact_labels(batch_u)
    assert autocast_seen == [False]
    assert torch.equal(mixed_demo, demo_c) and torch.equal(mixed_robot, robot_c)

    laq = cached.method.laq
    before = {k: v.clone() for k, v in laq.state_dict().items()}
    cached.train()
    assert not laq.training
    out = cached(batch_c, generator=torch.Generator().manual_seed(0))
    out.total.backward()
    assert all(not p.requires_grad and p.grad is None for p in laq.parameters())
    assert cached.method.lact_head.weight.grad is not None and cached.method.queries.grad is not None
    opt = torch.optim.SGD([p for p in cached.parameters() if p.requires_grad], lr=1.0)
    opt.step()
    assert all(torch.equal(before[k], v) for k, v in laq.state_dict().items())
    assert torch.equal(cached.method.lact_labels(batch_c)[0], demo_c)


def test_inference_runs_neither_the_lact_head_nor_the_laq(tiny_datasets, tmp_path) -> None:
    policy, batch, _ = _build(tiny_datasets, tmp_path)
    method = policy.method
    calls = []
    original = method.laq.encode
    method.laq.encode = lambda *a: calls.append("laq") or original(*a)
    method.lact_head.register_forward_hook(lambda *_: calls.append("head"))
    policy.eval()
    frames = torch.randint(0, 255, (1, 16, 3, 32, 32), dtype=torch.uint8)
    prepared = method.prepare_demo(frames)
    assert prepared["demo_features"].shape[1] == method.demo_encoder.video.num_tokens
    infer = _infer(batch)
    a = policy.predict_actions(infer, generator=torch.Generator().manual_seed(1))
    # the cached code rows are dropped: the same actions as from the video tokens alone
    n = method.demo_encoder.video.num_tokens
    b = policy.predict_actions(
        {**infer, "demo_features": infer["demo_features"][:, :n]}, generator=torch.Generator().manual_seed(1)
    )
    assert calls == []
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    with torch.no_grad():
        method.lact_head.weight.add_(1.0)
    c = policy.predict_actions(infer, generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(a, c, rtol=0, atol=0)
    # training runs the head; the LAQ labels are all cached (demo rows and the robot table)
    policy.train()
    policy(batch, generator=torch.Generator().manual_seed(0))
    assert calls.count("head") == 1 and calls.count("laq") == 0


@pytest.mark.parametrize("lact_loss", ["ce", "regression"])
def test_short_training_run_logs_the_lact_losses(tiny_datasets, tmp_path, lact_loss) -> None:
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=3, warmup_steps=0, checkpoint_every=3)
    overrides = [f"method.{k}={v}" for k, v in {**TINY_METHOD, "lact_loss": lact_loss}.items()]
    (run,) = load_experiment(exp, [*overrides, f"data.demo_cache_dir={tmp_path / 'cache'}"])
    train(run, tmp_path / "run", progress=False)
    records = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    losses = [r for r in records if "loss/act" in r]
    assert len(losses) == 3
    for r in losses:
        assert {"loss/act", "loss/lact_demo", "loss/lact_robot"} <= set(r)
        assert all(math.isfinite(r[k]) for k in ("loss/act", "loss/lact_demo", "loss/lact_robot"))
        # 8 codes: an untrained head is near uniform, CE ~ ln 8
        assert lact_loss == "regression" or 0.5 < r["loss/lact_demo"] < 2 * math.log(8)


def test_pretrain_laq_cli(tiny_datasets, tmp_path, capsys) -> None:
    robot, _ = tiny_datasets
    out = tmp_path / "laq"
    args = ["pretrain", "laq", str(robot), "--out", str(out), "--steps", "3", "--offset", "4"]
    assert main([*args, "--size", "tiny", "--batch-size", "2", "--no-progress"]) == 0
    weights = out / "model.safetensors"
    assert weights.is_file() and not list(out.glob(".*tmp*"))
    assert "final recon loss" in capsys.readouterr().out
    records = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == [1, 2, 3] and all(math.isfinite(r["loss/recon"]) for r in records)
    assert (out / "checkpoints" / "latest").read_text().strip() == "step_00000003"
    trained = LAQConfig(size="tiny", pretrained=str(weights), frozen=True).build()
    fresh = LAQConfig(size="tiny").build()
    pairs = zip(trained.state_dict().values(), fresh.state_dict().values(), strict=True)
    assert any(not torch.equal(a, b) for a, b in pairs)

    assert main([*args, "--size", "tiny", "--batch-size", "2"]) == 2  # a finished run, no --resume
    assert "finished run" in capsys.readouterr().err
    assert main([*args, "--size", "tiny", "--camera", "observation.images.frnt"]) == 2
    assert "observation.images.front" in capsys.readouterr().err
    assert main(["pretrain", "lapa-laq", str(tmp_path / "nope"), "--size", "tiny", "--steps", "1"]) == 2
    assert main([*args, "--size", "tiny", "--offset", "1000"]) == 2
    assert main([*args, "--size", "tiny", "--checkpoint-every", "0"]) == 2


def test_pretrain_laq_resume_matches_an_uninterrupted_run(tiny_datasets, tmp_path) -> None:
    robot, _ = tiny_datasets
    common = ["pretrain", "lapa-laq", str(robot), "--offset", "4", "--size", "tiny", "--batch-size", "2"]
    common += ["--checkpoint-every", "2", "--no-progress"]
    assert main([*common, "--out", str(tmp_path / "straight"), "--steps", "4"]) == 0
    assert main([*common, "--out", str(tmp_path / "halves"), "--steps", "2"]) == 0
    assert (
        main([*common, "--out", str(tmp_path / "halves"), "--steps", "4", "--offset", "5", "--resume"]) == 2
    )
    assert main([*common, "--out", str(tmp_path / "halves"), "--steps", "4", "--resume"]) == 0
    straight = load_file(str(tmp_path / "straight" / "model.safetensors"))
    halves = load_file(str(tmp_path / "halves" / "model.safetensors"))
    assert straight.keys() == halves.keys()
    assert all(torch.equal(straight[k], halves[k]) for k in straight)

    def logged(run: str) -> list[dict]:  # each line without its wall-clock "time"
        lines = (tmp_path / run / "metrics.jsonl").read_text().splitlines()
        return [{k: v for k, v in json.loads(line).items() if k != "time"} for line in lines]

    assert logged("halves") == logged("straight") and len(logged("straight")) == 4


def test_regression_loss_targets_the_continuous_latents(tiny_datasets, tmp_path) -> None:
    method_cfg = {**TINY_METHOD, "lact_loss": "regression"}
    cached, batch_c, _ = build_tiny_policy(
        tiny_datasets, tmp_path, method_cfg, cache=True, picks=(0, 0.5, 1.0)
    )
    uncached, batch_u, _ = build_tiny_policy(
        tiny_datasets, tmp_path, method_cfg, cache=False, picks=(0, 0.5, 1.0)
    )
    method = cached.method
    n = method.demo_encoder.video.num_tokens
    assert batch_c["demo_features"].shape[1] == n + 8 + 8 * 4  # video, code rows, latent rows
    assert method.lact_head.out_features == 4 * 16  # L * quant_dim
    uncached.load_state_dict(cached.state_dict())
    demo_c, robot_c = method.lact_labels(batch_c)
    demo_u, robot_u = uncached.method.lact_labels(batch_u)
    assert demo_c.shape == (3, 8, 4, 16) and robot_c.shape == (3, 4, 16) and demo_c.dtype == torch.float32
    torch.testing.assert_close(demo_c, demo_u, rtol=2e-3, atol=2e-3)  # the cache stores float16
    torch.testing.assert_close(robot_c, robot_u, rtol=0, atol=0)
    first, last = _robot_pairs(tiny_datasets[0], uncached.method, batch_u)
    torch.testing.assert_close(robot_c, method.laq.latent_delta(first, last))
    # the cached codes are still the CE labels
    assert torch.equal(
        method.demo_encoder.split(batch_c["demo_features"])[1],
        uncached.method.demo_encoder.segment_codes(batch_u["demo_frames"]),
    )

    cached.train()
    out = cached(batch_c, generator=torch.Generator().manual_seed(0))
    assert {"loss/lact_demo", "loss/lact_robot"} <= {f"loss/{k}" for k in out.terms}
    vl_out = None

    def grab(_module, _inputs, output):
        nonlocal vl_out
        vl_out = output

    handle = method.lact_head.register_forward_hook(grab)
    out = cached(batch_c, generator=torch.Generator().manual_seed(0))
    handle.remove()
    pred = vl_out.unflatten(-1, (4, 16))
    expected = torch.nn.functional.mse_loss(pred[:, :8], demo_c)
    torch.testing.assert_close(out.terms["lact_demo"].detach(), expected.detach())
    out.total.backward()
    assert method.lact_head.weight.grad is not None
    assert all(p.grad is None for p in method.laq.parameters())


@pytest.mark.parametrize("lact_loss", ["ce", "regression"])
def test_robot_labels_come_from_the_precomputed_table(tiny_datasets, tmp_path, lact_loss) -> None:
    """Every frame's row equals the LAQ on (o_t, o_{min(t+H, T-1)}), the clamped end included."""
    method_cfg = {**TINY_METHOD, "lact_loss": lact_loss}
    policy, _, data = build_tiny_policy(tiny_datasets, tmp_path, method_cfg, cache=True)
    method, samples, dataset = policy.method, data.samples, data.dataset
    h = method.horizon
    assert h == 16
    start = 0
    for episode in samples.base.episode_indices[:2]:
        length = dataset.episode(episode).length
        assert length > h + 1  # some unclamped pairs, and the clamp from t = T - H on
        picks = sorted({0, 1, length - h - 1, length - h, length - 2, length - 1})
        batch = collate([samples[start + t] for t in picks])
        assert batch["frame_index"].tolist() == picks and set(batch["episode_index"].tolist()) == {episode}
        first, last = _robot_pairs(tiny_datasets[0], method, batch)
        rows = batch[ROBOT_LABELS]
        assert rows.shape == (len(picks), 4, 1 if lact_loss == "ce" else 17)
        pad = batch[f"{ROBOT_LABELS}_is_pad"]
        assert pad.tolist() == [t + h >= length for t in picks]
        codes, _ = method.laq.encode(first, last)
        assert torch.equal(rows[..., 0].long(), codes)
        robot = method.lact_labels(batch)[1]
        if lact_loss == "ce":
            assert torch.equal(robot, codes)
        else:
            torch.testing.assert_close(robot, method.laq.latent_delta(first, last).float())
        start += length
    # the tables are in the cache, stored in float32
    files = sorted((tmp_path / "cache").rglob("*.safetensors"))
    stored = [read_feature_file(f) for f in files]
    tables = [t for t in stored if t.shape[1:] == rows.shape[1:]]
    assert len(tables) == len(samples.base.episode_indices)


def test_training_step_neither_runs_the_laq_nor_reads_future_frames(tiny_datasets, tmp_path) -> None:
    policy, _, data = _build(tiny_datasets, tmp_path)
    method, samples = policy.method, data.samples
    requirements = method.data_requirements()
    assert requirements.extra == () and requirements.robot_video is None
    assert [r.name for r in requirements.frame_labels] == [ROBOT_LABELS]
    # fetching samples decodes only the VLM cameras at t (no o_{t+H}; the demo features are cached)
    dataset, reads = samples.base.dataset, []
    read_frames = dataset.read_frames
    dataset.read_frames = lambda camera, episode, idx: (
        reads.append(list(idx)) or read_frames(camera, episode, idx)
    )
    fetched = []
    for index in (0, 5, len(samples) - 1):
        reads.clear()
        fetched.append(samples[index])
        t = int(fetched[-1]["frame_index"])
        assert reads and all(r == [t] for r in reads), (t, reads)
    batch = collate(fetched)
    assert {k for k in batch if k.startswith("lact")} == {ROBOT_LABELS, f"{ROBOT_LABELS}_is_pad"}

    def boom(*_args):
        raise AssertionError("the LAQ ran in a training step")

    method.laq.encode = method.laq.latent_delta = boom
    policy.train()
    out = policy(batch, generator=torch.Generator().manual_seed(0))
    out.total.backward()
    assert {"lact_demo", "lact_robot"} <= set(out.terms) and torch.isfinite(out.total)


def test_cached_rerun_trains_without_the_laq(tiny_datasets, tmp_path, monkeypatch) -> None:
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=2, warmup_steps=0, checkpoint_every=2)
    overrides = [f"method.{k}={v}" for k, v in TINY_METHOD.items()]
    (run,) = load_experiment(exp, [*overrides, f"data.demo_cache_dir={tmp_path / 'cache'}"])
    train(run, tmp_path / "first", progress=False)  # fills the cache (demo rows and robot tables)
    laq_class = type(LAQConfig(size="tiny").build())

    def boom(*_args):
        raise AssertionError("the LAQ ran although every label is cached")

    monkeypatch.setattr(laq_class, "encode", boom)
    monkeypatch.setattr(laq_class, "latent_delta", boom)
    train(run, tmp_path / "second", progress=False)
    records = [json.loads(x) for x in (tmp_path / "second" / "metrics.jsonl").read_text().splitlines()]
    assert len([r for r in records if "loss/lact_robot" in r]) == 2


def test_robot_label_cache_key_follows_the_laq_weights_horizon_camera_and_size(
    tiny_datasets, tmp_path
) -> None:
    policy, _, data = _build(tiny_datasets, tmp_path)
    method = policy.method
    labeller = method.frame_labeller(ROBOT_LABELS)
    camera = method.config.lact_camera
    key = frame_label_key(labeller.cache_key(), camera, method.horizon, None)
    assert key == frame_label_key(method.frame_labeller(ROBOT_LABELS).cache_key(), camera, 16, None)
    others = {
        frame_label_key(labeller.cache_key(), camera, 8, None),
        frame_label_key(labeller.cache_key(), "observation.images.wrist", 16, None),
        frame_label_key(labeller.cache_key(), camera, 16, 64),
        frame_label_key(type(labeller)(method.demo_encoder, latents=True).cache_key(), camera, 16, None),
    }
    assert key not in others and len(others) == 4
    # a changed LAQ weight (e.g. a retrained LAQ loaded into the method) changes the key and the files
    before = {p for p in (tmp_path / "cache").rglob("*.safetensors")}
    state = method.laq.state_dict()
    name = next(k for k, v in state.items() if v.is_floating_point() and v.numel() > 1)
    state[name] = state[name] + 0.5
    method.laq.load_state_dict(state)
    changed = frame_label_key(method.frame_labeller(ROBOT_LABELS).cache_key(), camera, 16, None)
    assert changed != key
    data.attach_method(method)  # relabels into new files, the old ones untouched
    added = {p for p in (tmp_path / "cache").rglob("*.safetensors")} - before
    assert {p.parent.name for p in added} >= {changed[:16]}


def test_defaults_flag_the_paper_encoders_built_without_weights() -> None:
    from methods.vivla.config import ViVLAConfig

    cfg = ViVLAConfig()
    assert (cfg.encoder_size, cfg.laq_size, cfg.encoder_pretrained, cfg.laq_pretrained) == (
        "vitl",
        "full",
        None,
        None,
    )
    assert cfg.random_frozen_encoders() == [
        "encoder_pretrained (V-JEPA 2 ViT-L)",
        "laq_pretrained (LAPA LAQ, full)",
    ]
    weighted = ViVLAConfig(encoder_pretrained="/models/vjepa2", laq_pretrained="/models/LAPA/laq_openx.pt")
    assert weighted.random_frozen_encoders() == []
    assert ViVLAConfig(**ViVLAConfig.tiny_overrides).random_frozen_encoders() == []
