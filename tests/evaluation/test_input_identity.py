"""One demo, five paths: training, the evaluator, the policy server, the MCAP exporter and the benches.

Each path gets the demonstration its own way (a training sample of the paired robot episode, an
evaluation demo episode, a whole video sent by a client, a run's dataset episode, a bench subject); the
method must receive the same frames and, through its encoder, the same inputs from each. The demo dataset's
pairing is permuted so that a path which took the robot episode's index as the demo's would fail.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from framework.config.loader import load_experiment
from framework.core import DEMO_FEATURES, DEMO_FRAMES, DEMO_PAIR, METHODS
from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.mcap_io.exporter import EpisodeSource
from framework.data.samples import demo_pair_indices
from framework.evaluation.demos import DemoSource
from framework.perf.setup import Subject, demo_input
from framework.results.run_mcap import episode_demo
from framework.serving.load import load_policy
from framework.training.loop import train
from tests.helpers import build_tiny_policy, write_experiment

ROBOT_EPISODE = 2  # paired with demo episode 3 below


@pytest.fixture(scope="module")
def permuted(tiny_datasets, tmp_path_factory) -> tuple[Path, Path]:
    """The tiny datasets with a demo dataset whose pairing is not the identity (demos swapped per task)."""
    robot, demo = tiny_datasets
    copy = tmp_path_factory.mktemp("permuted") / "demo"
    shutil.copytree(demo, copy)
    pairing = json.loads((copy / "meta" / "pairing.json").read_text())
    pairing["pairs"] = [[1, 0], [0, 1], [3, 2], [2, 3]]  # [demo, robot]
    (copy / "meta" / "pairing.json").write_text(json.dumps(pairing))
    return robot, copy


def _training_sample(samples, episode: int) -> dict:
    """The first training sample of robot ``episode``."""
    for i in range(len(samples)):
        sample = samples[i]
        if int(sample["episode_index"]) == episode and int(sample["frame_index"]) == 0:
            return sample
    raise AssertionError(f"no sample of episode {episode}")


def _trained_run(datasets, tmp_path: Path, method: dict) -> Path:
    tmp_path.mkdir(parents=True, exist_ok=True)
    exp = write_experiment(tmp_path / "exp.yaml", datasets, steps=1, warmup_steps=0, checkpoint_every=1)
    overrides = [f"method.{k}={v}" for k, v in method.items()] + [f"data.demo_cache_dir={tmp_path / 'cache'}"]
    (run,) = load_experiment(exp, overrides)
    train(run, tmp_path / "run", progress=False)
    return tmp_path / "run"


@pytest.mark.parametrize("name", ["seetraceact", "uniskill"])
def test_one_demo_reaches_the_method_identically_on_every_path(name: str, permuted, tmp_path) -> None:
    robot_root, demo_root = permuted
    method = {"type": name, **METHODS.get(name).tiny_overrides}
    policy, _, data = build_tiny_policy(permuted, tmp_path / "train", method, cache=False, picks=(0,))
    requirements = policy.method.data_requirements()
    demo = LeRobotV3Dataset(demo_root)
    demo_episode = 3
    request = requirements.demo or requirements.demo_pair
    camera = request.camera or demo.camera_keys[0]
    video = demo.read_frames(camera, demo_episode, np.arange(demo.episode(demo_episode).length))  # as sent
    assert not np.array_equal(video, demo.read_frames(camera, ROBOT_EPISODE, np.arange(len(video))))

    evaluator = DemoSource(requirements, demo_root, (robot_root, demo_root)).demo(demo_episode).frames
    run_dir = _trained_run(permuted, tmp_path / "serve", method)
    served, spec = load_policy(run_dir)
    server = spec.demo_processor.from_video(video)
    (saved_run,) = load_experiment(run_dir / "config.yaml")
    exporter, _ = episode_demo(saved_run.config, EpisodeSource(robot_root, ROBOT_EPISODE), served)
    bench, _ = demo_input(Subject(name, data.config, policy, {}, data), ROBOT_EPISODE)
    sample = _training_sample(data.samples, ROBOT_EPISODE)

    if requirements.demo is not None:  # a demo video: the same T frames on every path
        frames = sample[DEMO_FRAMES]
        assert frames.shape == (request.num_frames, 3, *frames.shape[2:])
        for other in (evaluator, server, exporter, bench):
            assert other is not None and torch.equal(torch.as_tensor(other), frames)
        # and the method's inputs: the encoder features training caches equal those of the served frames
        cached, _, cached_data = build_tiny_policy(permuted, tmp_path / "cached", method, picks=(0,))
        cached.load_state_dict(policy.state_dict())
        features = _training_sample(cached_data.samples, ROBOT_EPISODE)[DEMO_FEATURES]
        with torch.no_grad():
            prepared = policy.method.prepare_demo(server.unsqueeze(0))[DEMO_FEATURES][0]
        torch.testing.assert_close(features.float(), prepared, rtol=1e-2, atol=1e-2)
    else:  # demo pairs (UniSkill): the whole demo, whose frames at the mapped indices are training's pair
        assert exporter is None  # the exporter asks for no traces of a demo-pair method
        for other in (server, bench):
            assert torch.equal(torch.as_tensor(other), evaluator)
        robot_length = data.dataset.episode(ROBOT_EPISODE).length
        j, k = demo_pair_indices(0, robot_length, len(evaluator), request.interval, request.mapping)
        assert torch.equal(sample[DEMO_PAIR], evaluator[[j, k]])
