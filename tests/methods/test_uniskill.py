"""UniSkill behaviour: the t -> j demo-index mapping by hand, the data layer's demo pair, one skill token
reaching the VLM, the frozen ISD, the per-demo skill table computed once per rollout, a short training
run, `dcvla pretrain uniskill-isd`, and a falling FSD loss."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from backbones.uniskill.config import ISDConfig
from backbones.uniskill.fsd import FuturePredictor, train_isd_fsd
from backbones.uniskill.isd import build_isd
from framework.cli import main
from framework.config.loader import load_experiment
from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.samples import demo_pair_indices, load_pairing
from framework.inference import PolicyRunner
from framework.policy import ACTION_LOSS
from framework.training.loop import train
from methods.uniskill.config import UniSkillConfig
from methods.uniskill.method import SKILL_TABLE
from tests.helpers import build_tiny_policy, write_experiment

TINY_METHOD = {"type": "uniskill", **UniSkillConfig.tiny_overrides, "skill_interval": 4}


def _build(datasets, tmp_path, **fields):
    return build_tiny_policy(datasets, tmp_path, {**TINY_METHOD, **fields}, picks=(0, 0.5, 1.0))


def test_demo_pair_indices_by_hand() -> None:
    # progress: j = round(t / (L_robot - 1) * (L_demo - 1)); L_robot 11, L_demo 21 -> j = 2 t
    assert demo_pair_indices(0, 11, 21, 5) == (0, 5)
    assert demo_pair_indices(3, 11, 21, 5) == (6, 11)
    assert demo_pair_indices(8, 11, 21, 5) == (16, 20)  # j + k clamps at the demo end
    assert demo_pair_indices(10, 11, 21, 5) == (20, 20)
    assert demo_pair_indices(14, 11, 21, 5) == (20, 20)  # past the robot episode: the demo's last frame
    # L_robot 21, L_demo 11: j = round(t / 2) (half to even), k counts demo frames (unscaled)
    assert demo_pair_indices(3, 21, 11, 4) == (2, 6)
    assert demo_pair_indices(5, 21, 11, 4) == (2, 6)
    assert demo_pair_indices(7, 21, 11, 4) == (4, 8)
    assert demo_pair_indices(0, 1, 11, 4) == (0, 4)  # a one-frame robot episode
    # raw: j = t, clamped
    assert demo_pair_indices(3, 11, 21, 5, "raw") == (3, 8)
    assert demo_pair_indices(18, 11, 21, 5, "raw") == (18, 20)
    assert demo_pair_indices(30, 11, 21, 5, "raw") == (20, 20)
    with pytest.raises(ValueError, match="mapping"):
        demo_pair_indices(0, 11, 21, 5, "scaled")


@pytest.mark.parametrize("mapping", ["progress", "raw"])
def test_samples_carry_the_mapped_demo_pair(tiny_datasets, tmp_path, mapping) -> None:
    _, batch, _ = _build(tiny_datasets, tmp_path, index_mapping=mapping)
    robot_root, demo_root = tiny_datasets
    robot, demo = LeRobotV3Dataset(robot_root), LeRobotV3Dataset(demo_root)
    pairing = load_pairing(demo, robot)
    assert batch["demo_pair"].shape[:3] == (3, 2, 3) and batch["demo_pair"].dtype == torch.uint8
    for b in range(3):
        episode, t = int(batch["episode_index"][b]), int(batch["frame_index"][b])
        demo_ep = pairing[episode]
        j = demo_pair_indices(t, robot.episode(episode).length, demo.episode(demo_ep).length, 4, mapping)
        camera = demo.camera_keys[0]
        expected = demo.read_frames(camera, demo_ep, list(j)).transpose(0, 3, 1, 2)
        np.testing.assert_array_equal(batch["demo_pair"][b].numpy(), expected)


def test_one_skill_token_reaches_the_vlm(tiny_datasets, tmp_path) -> None:
    policy, batch, _ = _build(tiny_datasets, tmp_path)
    hooks = policy.method.hook_inputs(batch, training=True)
    assert hooks.video_tokens.shape == (3, 1, policy.backbone.hidden_size) and hooks.query_tokens is None
    seen = {}
    original = policy.backbone.encode

    def spy(*args, **kwargs):
        seen["vl"] = original(*args, **kwargs)
        return seen["vl"]

    policy.backbone.encode = spy
    policy.train()
    out = policy(batch, generator=torch.Generator().manual_seed(0))
    assert seen["vl"].psi.shape[1] == 1 and seen["vl"].z.shape[1] == 0
    assert set(out.terms) == {ACTION_LOSS}  # no auxiliary loss


def test_isd_is_frozen_and_the_projection_trains(tiny_datasets, tmp_path) -> None:
    policy, batch, _ = _build(tiny_datasets, tmp_path)
    method = policy.method
    assert not any(p.requires_grad for p in method.isd.parameters())
    before = {k: v.clone() for k, v in method.isd.state_dict().items()}
    proj = method.proj.weight.detach().clone()
    opt = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-2)
    policy.train()
    assert not method.isd.training
    policy(batch, generator=torch.Generator().manual_seed(0)).total.backward()
    assert all(p.grad is None for p in method.isd.parameters())
    opt.step()
    assert all(torch.equal(before[k], v) for k, v in method.isd.state_dict().items())
    assert not torch.equal(proj, method.proj.weight)


def test_rollout_computes_the_skill_table_once_and_indexes_it_by_step(tiny_datasets, tmp_path) -> None:
    policy, batch, data = _build(tiny_datasets, tmp_path, index_mapping="progress")
    method = policy.method
    runner = PolicyRunner(policy, data.normalizer, "observation.state", "action", 0)
    calls: list[int] = []
    handle = method.isd.register_forward_hook(lambda _m, args, _o: calls.append(args[0].shape[0]))
    picked: list[torch.Tensor] = []
    original = method.demo_indices

    def record(*args):
        picked.append(original(*args))
        return picked[-1]

    method.demo_indices = record
    demo = LeRobotV3Dataset(tiny_datasets[1])
    length = demo.episode(0).length
    frames = demo.read_frames(demo.camera_keys[0], 0, list(range(length))).transpose(0, 3, 1, 2)
    runner.reset("pick", demo_frames=frames, episode_length=2 * length - 1)
    assert calls == [length] and runner._demo[SKILL_TABLE].shape == (1, length, 64)
    state = np.zeros(data.state_dim, dtype=np.float32)
    for _ in range(3):
        runner.predict_chunk(batch["images"][0], state, executed=4)
    handle.remove()
    assert calls == [length]  # no ISD call after reset
    assert runner.step == 12
    # progress mapping with L_robot = 2 L_demo - 1: j = round(t / 2) for t = 0, 4, 8
    assert [int(j) for j in picked] == [0, 2, 4]
    table = runner._demo[SKILL_TABLE][0]
    expected = method.isd(torch.as_tensor(frames[[2]]), torch.as_tensor(frames[[6]]))[0]
    torch.testing.assert_close(table[2], expected)


def test_short_training_run_logs_the_action_loss(tiny_datasets, tmp_path) -> None:
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=3, warmup_steps=0, checkpoint_every=3)
    overrides = [f"method.{k}={v}" for k, v in TINY_METHOD.items()]
    (run,) = load_experiment(exp, [*overrides, f"data.demo_cache_dir={tmp_path / 'cache'}"])
    train(run, tmp_path / "run", progress=False)
    records = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    losses = [r for r in records if "loss/act" in r]
    assert len(losses) == 3 and all(math.isfinite(r["loss/act"]) for r in losses)
    assert not [k for r in losses for k in r if k.startswith("loss/") and k not in {"loss/act", "loss/total"}]


def test_pretrain_uniskill_isd_cli(tiny_datasets, tmp_path, capsys) -> None:
    robot, demo = tiny_datasets
    out = tmp_path / "isd"
    args = ["pretrain", "uniskill-isd", str(robot), str(demo), "--out", str(out), "--interval", "4"]
    assert main([*args, "--steps", "3", "--size", "tiny", "--batch-size", "2", "--no-progress"]) == 0
    weights = out / "model.safetensors"
    assert weights.is_file() and not list(out.glob(".*tmp*"))
    assert "wrote" in capsys.readouterr().out
    records = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == [1, 2, 3]
    assert all(math.isfinite(r["loss/fsd_mse"]) for r in records)
    trained = build_isd(ISDConfig(size="tiny", pretrained=str(weights)))
    fresh = build_isd(ISDConfig(size="tiny"))
    pairs = zip(trained.state_dict().values(), fresh.state_dict().values(), strict=True)
    assert any(not torch.equal(a, b) for a, b in pairs)
    assert all(not p.requires_grad for p in trained.parameters())

    assert main([*args, "--size", "tiny", "--camera", "observation.images.frnt"]) == 2
    assert "observation.images.front" in capsys.readouterr().err
    assert main(["pretrain", "uniskill-isd", str(tmp_path / "nope"), "--size", "tiny"]) == 2
    assert main([*args, "--size", "tiny", "--interval", "1000"]) == 2
    (tmp_path / "file").write_text("")
    assert main([*args[:4], "--out", str(tmp_path / "file"), "--size", "tiny"]) == 2  # --out is a file


def test_pretrain_uniskill_isd_resume_matches_an_uninterrupted_run(tiny_datasets, tmp_path) -> None:
    robot, demo = tiny_datasets
    common = ["pretrain", "uniskill-isd", str(robot), str(demo), "--interval", "4", "--size", "tiny"]
    common += ["--batch-size", "2", "--resolution", "32", "--checkpoint-every", "3", "--no-progress"]
    assert main([*common, "--out", str(tmp_path / "straight"), "--steps", "6"]) == 0
    assert main([*common, "--out", str(tmp_path / "halves"), "--steps", "3"]) == 0
    assert main([*common, "--out", str(tmp_path / "halves"), "--steps", "6"]) == 2  # needs --resume
    assert main([*common, "--out", str(tmp_path / "halves"), "--steps", "6", "--resume"]) == 0
    straight = load_file(str(tmp_path / "straight" / "model.safetensors"))
    halves = load_file(str(tmp_path / "halves" / "model.safetensors"))
    assert straight.keys() == halves.keys()
    assert all(torch.equal(straight[k], halves[k]) for k in straight)


def test_pretrain_uniskill_isd_takes_the_depth_and_rgb_weights(tiny_datasets, tmp_path) -> None:
    from transformers import DepthAnythingForDepthEstimation, ResNetModel

    from backbones.uniskill.isd import _depth_config, _resnet_config

    torch.manual_seed(5)  # weights that differ from the ISD's own random init (seed 0)
    depth, rgb = DepthAnythingForDepthEstimation(_depth_config("tiny")), ResNetModel(_resnet_config("tiny"))
    depth.save_pretrained(tmp_path / "depth")
    rgb.save_pretrained(tmp_path / "rgb")
    robot, _ = tiny_datasets
    args = ["pretrain", "uniskill-isd", str(robot), "--out", str(tmp_path / "isd"), "--interval", "4"]
    args += ["--steps", "1", "--size", "tiny", "--batch-size", "2", "--lr", "1e-12", "--no-progress"]
    args += ["--depth-pretrained", str(tmp_path / "depth"), "--rgb-pretrained", str(tmp_path / "rgb")]
    assert main(args) == 0
    saved = load_file(str(tmp_path / "isd" / "model.safetensors"))
    for key, value in depth.state_dict().items():  # frozen: exactly the directory's
        assert torch.equal(saved[f"depth_model.{key}"], value), key
    for key, value in rgb.state_dict().items():  # trained one step at lr 1e-12: the directory's
        if value.is_floating_point() and "running" not in key:
            torch.testing.assert_close(saved[f"rgb.{key}"], value, atol=1e-6, rtol=0), key
    assert main([*args[:-4], "--depth-pretrained", str(tmp_path / "none")]) == 2  # not a model dir


def test_fsd_loss_falls(tiny_datasets) -> None:
    torch.manual_seed(0)
    dataset = LeRobotV3Dataset(tiny_datasets[0])
    camera = dataset.camera_keys[0]
    frames = torch.from_numpy(dataset.read_frames(camera, 0, [0, 4, 8, 12]).transpose(0, 3, 1, 2).copy())
    batch = (frames[[0, 1]], frames[[2, 3]])
    isd = build_isd(ISDConfig(size="tiny", frozen=False))
    depth = {k: v.clone() for k, v in isd.depth_model.state_dict().items()}
    predictor = FuturePredictor(isd.out_dim, resolution=32, width=16)
    history = train_isd_fsd(isd, predictor, iter(lambda: batch, None), steps=30, lr=3e-3)
    assert np.mean(history.loss[-3:]) < 0.7 * np.mean(history.loss[:3])
    assert all(torch.equal(depth[k], v) for k, v in isd.depth_model.state_dict().items())


def test_hindsight_skills_come_from_the_robot_video_in_training_only(tiny_datasets, tmp_path) -> None:
    policy, batch, _ = _build(tiny_datasets, tmp_path, skill_source="robot")
    method = policy.method
    own = batch["skill_robot_pair"]
    assert own.shape[:2] == (3, 2)
    torch.testing.assert_close(method.skill(batch, training=True), method.isd(own[:, 0], own[:, 1]))
    demo = batch["demo_pair"]
    torch.testing.assert_close(method.skill(batch, training=False), method.isd(demo[:, 0], demo[:, 1]))
    assert not torch.equal(method.skill(batch, training=True), method.skill(batch, training=False))


def test_defaults_flag_the_full_isd_built_without_weights() -> None:
    cfg = UniSkillConfig()
    assert (cfg.isd_size, cfg.isd_pretrained, cfg.depth_pretrained) == ("full", None, None)
    assert cfg.random_frozen_encoders() == ["isd_pretrained (UniSkill ISD, full)"]
    assert UniSkillConfig(isd_pretrained="idm.pth", depth_pretrained="da").random_frozen_encoders() == []
    assert UniSkillConfig(isd_size="tiny").random_frozen_encoders() == []


def test_the_robocasa_client_path_picks_the_demo_rows_training_used() -> None:
    """The client's reset + executed steps, through the method's row pick, against the training rule."""
    import importlib.util
    from types import SimpleNamespace

    from methods.uniskill.method import UniSkillMethod
    from tests.helpers import REPO

    spec = importlib.util.spec_from_file_location("robocasa_client", REPO / "scripts/robocasa_client.py")
    client = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(client)
    messages: list[dict] = []

    class Policy:
        def infer(self, message: dict) -> dict:
            messages.append(message)
            return {"actions": np.zeros((16, 12), np.float32)}

    class Sim:
        def reset(self, task: str, seed: int) -> tuple[dict, str]:
            return {"images": {}, "state": np.zeros(16, np.float32)}, "open the drawer"

        def step(self, action: np.ndarray) -> tuple[dict, bool]:
            return {"images": {}, "state": np.zeros(16, np.float32)}, False

    horizon, executed, robot_length, demo_length = 500, 8, 250, 240  # RoboCasa: episodes ~ horizon / 2
    client.run_episode(
        Policy(), Sim(), "OpenDrawer", 0, np.zeros((demo_length, 8, 8, 3), np.uint8), horizon, executed
    )
    reset, steps = messages[0], messages[1:]
    assert reset["reset"] and len(steps) == math.ceil(horizon / executed)  # 62 chunks of 8, one of 4
    cfg = UniSkillConfig(isd_size="tiny")
    # the server gives the method episode_length only when the client sent one (framework.serving.requests)
    sent = reset.get("episode_length")
    frame_index = torch.arange(len(steps)) * executed  # t of each chunk: the executed actions so far
    served = UniSkillMethod.demo_indices(
        SimpleNamespace(config=cfg),
        frame_index,
        demo_length,
        None if sent is None else torch.full_like(frame_index, sent),
    )
    trained = [
        demo_pair_indices(int(t), robot_length, demo_length, cfg.skill_interval, cfg.index_mapping)[0]
        for t in frame_index
    ]
    assert served.tolist() == trained
    # the paper's rule (raw t, t + k): by hand, row j = t until the demo's last frame
    assert trained[:3] == [0, 8, 16] and trained[-1] == demo_length - 1
