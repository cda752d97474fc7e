"""The evaluation contract, checked from outside: a stub policy of known output and an environment that
records every action it receives and draws each camera differently. Each executed action must be exactly
the stub's output for that episode, chunk and row, un-normalized by the run's normalizer, computed here by
hand: its camera views (in the policy's order), its noise (from the episode's own noise seed), and only the
first ``executed_steps`` rows of each chunk."""

from __future__ import annotations

import functools
import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn

from framework.data.normalize import Normalizer
from tests.evaluation.helpers import stand_in_policy, write_seed_benchmark
from tests.evaluation.oracle import NoDemoMethod

CAMERAS = ("front", "side", "wrist")
CODES = {"front": 10.0, "side": 20.0, "wrist": 30.0}  # each camera's constant pixel value
SIZE, HORIZON, EXECUTED, MAX_STEPS, ACTION_DIM, MAX_ACTION_DIM = 8, 6, 4, 10, 7, 32
ACTION_SCALE = 2.0  # the run's min-max normalizer: action in [-2, 2] <-> [-1, 1]


class RecordingEnv:
    """Never succeeds; camera ``c`` is filled with ``CODES[c]``; every action is appended to ``log``."""

    def __init__(self, cameras: Any, log: Path) -> None:
        self.cameras, self.log = tuple(cameras), log
        self.action_space = SimpleNamespace(shape=(ACTION_DIM,))
        self.seed = self.steps = 0

    def _obs(self) -> dict[str, Any]:
        images = {c: np.full((SIZE, SIZE, 3), CODES[c], np.uint8) for c in self.cameras}
        return {"images": images, "state": np.full(9, 50.0, np.float32)}

    def reset(self, *, seed: int, options: dict | None = None) -> Any:
        self.seed, self.steps = seed, 0
        return self._obs(), {"success": False}

    def step(self, action: Any) -> Any:
        with open(self.log, "a") as f:
            f.write(
                json.dumps({"seed": self.seed, "step": self.steps, "action": np.asarray(action).tolist()})
                + "\n"
            )
        self.steps += 1
        return self._obs(), 0.0, False, False, {"success": False}

    def close(self) -> None:
        """Nothing to free."""


def recording_env(task: str, cameras: Any, image_size: int, *, log: Path) -> RecordingEnv:
    """``make_env`` of :func:`framework.evaluation.evaluate` (module level: picklable for processes)."""
    return RecordingEnv(cameras, log)


class StubPolicy(nn.Module):
    """Normalized action row = [mean of each view / 100, then noise] (``ACTION_DIM`` values)."""

    def __init__(self) -> None:
        super().__init__()
        self.method = NoDemoMethod()
        self.backbone = SimpleNamespace(
            config=SimpleNamespace(action_horizon=HORIZON, max_action_dim=MAX_ACTION_DIM)
        )

    def predict_actions(self, batch: dict[str, Any], noise: torch.Tensor, **_: Any) -> torch.Tensor:
        views = batch["images"].float().mean(dim=(2, 3, 4)) / 100  # (B, V)
        rows = views[:, None, :].expand(-1, HORIZON, -1)
        return torch.cat([rows, noise[:, :, : ACTION_DIM - rows.shape[-1]]], dim=-1)


def _policy(cameras: tuple[str, ...]):
    stats = {
        "observation.state": {"min": [0.0] * 9, "max": [100.0] * 9},
        "action": {"min": [-ACTION_SCALE] * ACTION_DIM, "max": [ACTION_SCALE] * ACTION_DIM},
    }
    normalizer = Normalizer(stats, {"observation.state": "min_max", "action": "min_max"})
    return stand_in_policy(StubPolicy(), normalizer, cameras, 9, ACTION_DIM, seed=99)


def expected_actions(seed: int, cameras: tuple[str, ...]) -> np.ndarray:
    """``(MAX_STEPS, A)``: what the env must receive, worked out without the evaluation code."""
    from framework.core.benchmark import noise_seed

    generator = torch.Generator().manual_seed(noise_seed(seed, "press_button", 3))
    rows = []
    for start in range(0, MAX_STEPS, EXECUTED):
        noise = torch.randn((HORIZON, MAX_ACTION_DIM), generator=generator).numpy()
        views = [CODES[c] / 100 for c in cameras]
        chunk = [
            np.array([*views, *noise[h, : ACTION_DIM - len(views)]]) * ACTION_SCALE for h in range(HORIZON)
        ]
        rows += chunk[: min(EXECUTED, MAX_STEPS - start)]
    return np.array(rows, np.float32)


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("cameras", [CAMERAS, ("wrist", "front")])
def test_executed_actions_are_the_policy_output_for_this_episode_chunk_and_cameras(
    tmp_path: Path, workers: int, cameras: tuple[str, ...]
) -> None:
    from framework.evaluation import evaluate

    seeds = [5, 17, 23]
    evaluation = {"executed_steps": EXECUTED, "max_steps": MAX_STEPS, "workers": workers, "seed": 3}
    entries = [{"task": "press_button", "seed": s, "initial_state": {}} for s in seeds]
    run = write_seed_benchmark(tmp_path / "bench", entries, SIZE, cameras, evaluation)
    log = tmp_path / "actions.jsonl"
    summary = evaluate(
        run, progress=False, make_env=functools.partial(recording_env, log=log), policy=_policy(cameras)
    )
    received: dict[int, list] = {}
    for line in log.read_text().splitlines():
        entry = json.loads(line)
        received.setdefault(entry["seed"], []).append(entry)
    assert sorted(received) == seeds
    for seed in seeds:
        steps = [e["step"] for e in received[seed]]
        assert steps == list(range(MAX_STEPS))  # every episode runs to its step limit, once
        got = np.array([e["action"] for e in received[seed]], np.float32)
        np.testing.assert_allclose(
            got, expected_actions(seed, cameras), rtol=0, atol=1e-5, err_msg=f"seed {seed}"
        )
    assert summary["episodes"] == 3 and summary["successes"] == 0
    assert summary["tasks"]["press_button"]["failures"] == {"timeout": 3}
