"""``data.demo_cameras``: training, the evaluator and the server read a mapped task's demo from its camera.

The tiny demo dataset has three cameras; one task's instruction is mapped to a camera that is not the
first, the other task is not mapped. The expected frames are read straight from the dataset at the uniform
indices worked out here (``round(linspace(0, L - 1, T))``), not through the demo processor.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from framework.config.loader import load_experiment, resolve
from framework.core import DEMO_FRAMES
from framework.core.benchmark import EvalEpisode
from framework.core.errors import InvalidInputError
from framework.core.method import DataRequirements, DemoVideo
from framework.data.demo_cameras import episode_names
from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.evaluation.demos import DemoSource
from framework.evaluation.demos import episode_names as eval_names
from framework.serving.client import PolicyClient
from framework.serving.load import load_policy
from framework.serving.server import PolicyServer, ServerThread
from framework.training.data import build_training_data
from framework.training.loop import train

MAPPED = "observation.images.side"  # the camera the first task is mapped to (not the dataset's first)
FRAMES = 4  # demo frames of the request (image_size None: no resize, so frames compare exactly)


def _raw(datasets, tmp: Path, demo_cameras: dict, method: dict | None = None) -> dict:
    robot, demo = datasets
    return {
        "name": "demo_cameras",
        "output_dir": str(tmp / "outputs"),
        "backbone": {"type": "gr00t_n15", "size": "tiny", "tune_llm": True},
        "method": method or {"type": "no_demo"},
        "data": {
            "dataset": str(robot),
            "demo_dataset": str(demo),
            "num_workers": 0,
            "cache_demo_features": False,
            "demo_cameras": demo_cameras,
        },
        "train": {"steps": 1, "batch_size": 2, "warmup_steps": 0, "checkpoint_every": 1, "device": "cpu"},
    }


def _expected(demo: LeRobotV3Dataset, camera: str, episode: int, frames: int = FRAMES) -> torch.Tensor:
    """``frames`` frames at round(linspace(0, L - 1, frames)) of ``camera``, (T, 3, H, W) uint8."""
    length = demo.episode(episode).length
    idx = [round(i * (length - 1) / (frames - 1)) for i in range(frames)]  # no .5 ties at these lengths
    return torch.from_numpy(demo.read_frames(camera, episode, idx).transpose(0, 3, 1, 2).copy())


def _paired_demo(demo_root: Path, robot_episode: int) -> int:
    pairs = json.loads((demo_root / "meta" / "pairing.json").read_text())["pairs"]
    return next(d for d, r in pairs if r == robot_episode)


@pytest.fixture(scope="module")
def setting(tiny_datasets):
    robot, demo = LeRobotV3Dataset(tiny_datasets[0]), LeRobotV3Dataset(tiny_datasets[1])
    default = demo.camera_keys[0]
    assert MAPPED in demo.camera_keys and default != MAPPED
    first = robot.episode(0).tasks[0]  # episodes 0, 1: task 0; 2, 3: task 1
    other = robot.episode(2).tasks[0]
    assert first != other
    return robot, demo, default, first, other


def test_training_evaluation_and_server_read_the_mapped_camera(tiny_datasets, setting, tmp_path) -> None:
    robot, demo, default, first, other = setting
    demo_cameras = {first: MAPPED}
    request = DataRequirements(demo=DemoVideo(num_frames=FRAMES, image_size=None))
    want = {  # robot episode -> the frames of its paired demo from the camera its task should use
        0: _expected(demo, MAPPED, _paired_demo(demo.root, 0)),
        2: _expected(demo, default, _paired_demo(demo.root, 2)),
    }
    assert not torch.equal(want[0], _expected(demo, default, _paired_demo(demo.root, 0)))

    # training: data.demo_cameras reaches the samples through the training-data builder
    data = build_training_data(resolve(_raw(tiny_datasets, tmp_path, demo_cameras), source="<test>"))
    samples = data.samples_for(request)
    for episode, frames in want.items():
        start = sum(robot.episode(e).length for e in range(episode))
        assert int(samples[start]["episode_index"]) == episode
        assert torch.equal(samples[start][DEMO_FRAMES], frames)

    # evaluation: the evaluation episode's task or instruction picks the camera
    source = DemoSource(request, demo.root, (robot.root, demo.root), demo_cameras)
    for task, instruction, episode, frames in (
        ("task_a", first, 0, want[0]),
        ("task_b", other, 2, want[2]),
    ):
        ep = EvalEpisode(task, 0, 0, instruction, {}, _paired_demo(demo.root, episode), 10, 0, False)
        assert torch.equal(source.demo(ep.demo_episode, eval_names(ep)).frames, frames)
    by_task = DemoSource(request, demo.root, (robot.root, demo.root), {"task_b": MAPPED})
    assert (
        by_task.camera_for(("task_b", other)) == MAPPED and by_task.camera_for(("task_a", first)) == default
    )

    # the server: a run trained with the map serves it; a multi-view demo is cut to the task's view
    (run,) = load_experiment(_experiment(tiny_datasets, tmp_path, demo_cameras))
    train(run, tmp_path / "run", progress=False)
    policy, spec = load_policy(tmp_path / "run")
    assert spec.demo_camera == default and dict(spec.demo_cameras) == demo_cameras
    with ServerThread(PolicyServer(policy, spec)) as server, PolicyClient(server.url) as client:
        assert client.metadata["demo_cameras"] == demo_cameras and client.metadata["demo_camera"] == default
        for prompt, task, camera in ((first, None, MAPPED), (other, None, default), (other, first, MAPPED)):
            episode = _paired_demo(demo.root, 0)
            length = demo.episode(episode).length
            views = {c: demo.read_frames(c, episode, np.arange(length)) for c in demo.camera_keys}
            reply = client.reset(prompt, demo=views, task=task)
            assert reply["demo_camera"] == camera and reply["demo_frames"] == 4
        with pytest.raises(Exception, match=r"no view 'observation.images.side'.*views sent: "):
            client.reset(first, demo={default: views[default]})


def _experiment(datasets, tmp: Path, demo_cameras: dict) -> Path:
    from methods.vid2robot.config import Vid2RobotConfig

    method = {"type": "vid2robot", **Vid2RobotConfig.tiny_overrides}
    path = tmp / "exp.yaml"
    path.write_text(yaml.safe_dump(_raw(datasets, tmp, demo_cameras, method), sort_keys=False))
    return path


def test_an_unknown_demo_camera_is_refused_naming_the_field_and_the_cameras(tiny_datasets, tmp_path) -> None:
    config = resolve(_raw(tiny_datasets, tmp_path, {"pick it": "observation.images.sidee"}), source="<test>")
    with pytest.raises(InvalidInputError) as err:
        build_training_data(config)
    message = str(err.value)
    assert "data.demo_cameras['pick it']" in message and "'observation.images.sidee'" in message
    assert "did you mean 'observation.images.side'" in message
    assert "observation.images.front, observation.images.side, observation.images.wrist" in message
    request = DataRequirements(demo=DemoVideo(num_frames=FRAMES))
    robot, demo = tiny_datasets
    with pytest.raises(InvalidInputError, match=r"data.demo_cameras\['pick it'\]"):
        DemoSource(request, demo, (robot, demo), {"pick it": "observation.images.sidee"})


def test_episode_names_read_the_benchmark_task_and_the_merged_source(tiny_datasets, tmp_path) -> None:
    copy = tmp_path / "robot"
    shutil.copytree(tiny_datasets[0], copy)
    instruction = LeRobotV3Dataset(copy).episode(1).tasks[0]
    rows = [
        {"episode_index": 1, "source": "/data/gr00t/single_panda_gripper.CloseDrawer", "source_episode": 7}
    ]
    (copy / "meta" / "merge.json").write_text(json.dumps({"sources": [], "episodes": rows}))
    (copy / "meta" / "benchmark.json").write_text(json.dumps({"episodes": [{"task": "a"}, {"task": "b"}]}))
    names = episode_names(LeRobotV3Dataset(copy), 1)
    assert names == ("b", "single_panda_gripper.CloseDrawer", "CloseDrawer", instruction)
    assert episode_names(LeRobotV3Dataset(copy), 3) == (LeRobotV3Dataset(copy).episode(3).tasks[0],)
