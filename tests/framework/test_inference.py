"""PolicyRunner: a trained run drives an episode from its directory."""

from __future__ import annotations

import numpy as np
import torch

from framework.config.loader import load_experiment
from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.inference import PolicyRunner
from framework.training.loop import train
from tests.helpers import write_experiment


def test_runner_from_run_directory_gives_unnormalized_chunks(tmp_path, tiny_datasets) -> None:
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=2, checkpoint_every=2)
    (run,) = load_experiment(exp)
    train(run, tmp_path / "run", progress=False)

    runner = PolicyRunner.from_run(tmp_path / "run", seed=3)
    dataset = LeRobotV3Dataset(tiny_datasets[0])
    cams = sorted(dataset.camera_keys)
    images = np.concatenate([dataset.read_frames(c, 0, [0]) for c in cams]).transpose(0, 3, 1, 2)
    state = dataset.read_columns(0, ["observation.state"])["observation.state"][0]
    runner.reset(dataset.tasks[0])
    chunk = runner.predict_chunk(images, state)
    assert chunk.shape == (16, 7) and chunk.dtype == np.float32 and np.isfinite(chunk).all()

    # The chunk is the policy's normalized output mapped back through the stored normalizer.
    again = PolicyRunner.from_run(tmp_path / "run", seed=3)
    again.reset(dataset.tasks[0])
    batch = {
        "images": torch.as_tensor(images)[None],
        "instruction": [dataset.tasks[0]],
        "state": torch.as_tensor(again.normalizer.normalize("observation.state", state))[None].float(),
        "embodiment_id": torch.tensor([31]),
    }
    normalized = again.policy.predict_actions(batch, generator=torch.Generator().manual_seed(3))[0].numpy()
    np.testing.assert_allclose(
        chunk, again.normalizer.unnormalize("action", normalized), rtol=1e-5, atol=1e-6
    )


def test_batched_sessions_match_one_at_a_time(tmp_path, tiny_datasets) -> None:
    """A session's chunk does not depend on the sessions sharing its batch; steps advance per session."""
    from framework.inference import BatchedPolicy

    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=2, checkpoint_every=2)
    (run,) = load_experiment(exp)
    train(run, tmp_path / "run", progress=False)
    dataset = LeRobotV3Dataset(tiny_datasets[0])
    cams = sorted(dataset.camera_keys)
    obs = []
    for t in (0, 5, 9):
        images = np.concatenate([dataset.read_frames(c, 0, [t]) for c in cams]).transpose(0, 3, 1, 2)
        obs.append((images, dataset.read_columns(0, ["observation.state"])["observation.state"][t]))

    policy = BatchedPolicy.from_run(tmp_path / "run", seed=11)
    sessions = [policy.start(dataset.tasks[0], episode_length=40 + i) for i in range(3)]
    together = policy.predict(
        sessions, np.stack([o[0] for o in obs]), np.stack([o[1] for o in obs]), executed=[4, None, 8]
    )
    assert together.shape == (3, 16, 7) and [s.step for s in sessions] == [4, 16, 8]

    alone = BatchedPolicy.from_run(tmp_path / "run", seed=11)
    for i, (images, state) in enumerate(obs):
        session = alone.start(dataset.tasks[0], episode_length=40 + i, seed=11 + i)
        chunk = alone.predict([session], images[None], state[None])[0]
        np.testing.assert_allclose(chunk, together[i], rtol=1e-4, atol=1e-5)
    assert not np.allclose(together[0], together[1])  # different noise and observations per session
