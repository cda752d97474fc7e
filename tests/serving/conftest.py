"""Fixtures of the policy-server tests: tiny trained runs (a demo-conditioned one and no_demo)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.helpers import write_experiment


def _train(tmp: Path, datasets: tuple[Path, Path], name: str, method: dict) -> Path:
    from framework.config.loader import load_experiment
    from framework.training.loop import train

    exp = write_experiment(tmp / f"{name}.yaml", datasets, steps=2, checkpoint_every=1)
    raw = yaml.safe_load(exp.read_text())
    raw.update(name=name, method=method)
    exp.write_text(yaml.safe_dump(raw, sort_keys=False))
    (run,) = load_experiment(exp)
    train(run, tmp / name, progress=False)
    return tmp / name


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory: pytest.TempPathFactory, tiny_datasets: tuple[Path, Path]) -> Path:
    """Run directory of a tiny vid2robot policy (4 uniform demo frames; checkpoints at steps 1 and 2)."""
    from methods.vid2robot.config import Vid2RobotConfig

    method = {"type": "vid2robot", **Vid2RobotConfig.tiny_overrides}
    return _train(tmp_path_factory.mktemp("serve_runs"), tiny_datasets, "served_vid2robot", method)


@pytest.fixture(scope="session")
def no_demo_run(tmp_path_factory: pytest.TempPathFactory, tiny_datasets: tuple[Path, Path]) -> Path:
    """Run directory of a tiny no_demo policy."""
    return _train(tmp_path_factory.mktemp("serve_runs"), tiny_datasets, "served_no_demo", {"type": "no_demo"})


@pytest.fixture(scope="session")
def episode(tiny_datasets: tuple[Path, Path]) -> dict:
    """A demo video ``(T, 32, 32, 3)`` and two robot observations of the tiny datasets, as clients send them.

    Returns:
        ``{"prompt", "demo", "observations": [({camera: (32, 32, 3) uint8}, (8,) float32), ...]}``.
    """
    from framework.data.lerobot_v3 import LeRobotV3Dataset

    robot, demo = LeRobotV3Dataset(tiny_datasets[0]), LeRobotV3Dataset(tiny_datasets[1])
    demo_cam = demo.camera_keys[0]
    video = demo.read_frames(demo_cam, 0, np.arange(demo.episode(0).length))
    states = robot.read_columns(0, ["observation.state"])["observation.state"]
    observations = []
    for t in (0, 4):
        images = {c: robot.read_frames(c, 0, [t])[0] for c in robot.camera_keys}
        observations.append((images, states[t].astype(np.float32)))
    return {"prompt": robot.tasks[0], "demo": video, "observations": observations}
