"""``data.demo_dataset`` equal to ``data.dataset`` means the robot's own episodes (no pairing file needed)."""

from __future__ import annotations

from framework.config.loader import load_experiment
from framework.training.data import build_training_data
from tests.helpers import write_experiment


def test_demo_dataset_equal_to_dataset_uses_its_own_episodes(tmp_path, tiny_datasets) -> None:
    robot, _ = tiny_datasets
    exp = write_experiment(tmp_path / "exp.yaml", (robot, robot))
    (run,) = load_experiment(exp)
    assert run.config.data.same_embodiment_demos
    data = build_training_data(run.config)  # the robot set has no meta/pairing.json: must not be asked for
    assert data.demo_dataset is None
