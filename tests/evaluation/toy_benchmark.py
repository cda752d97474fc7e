"""The toy benchmark ("toy_reach"), a third benchmark registered from the tests.

A synthetic LeRobot dataset (``framework.data.synthetic``) plus a simulator-free environment whose
verdict depends on the action it receives: an episode succeeds at its first step when the policy's first
action component is positive, else it times out after ``MAX_STEPS``. The environment logs what it
received, so tests check the evaluation records against the environment's own account, not against the
evaluation code. The first ``videos_per_task`` episodes record a rollout video.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from framework.core.benchmark import Benchmark, BenchmarkConfig, EvalEpisode, noise_seed
from framework.core.errors import InvalidInputError
from framework.core.registry import BENCHMARKS

TASK = "reach"
MAX_STEPS = 3  # step limit of a toy episode
SEEDS = (11, 12, 13, 14)  # the toy benchmark's evaluation seeds


def _features(root: Path) -> dict[str, Any]:
    return json.loads((root / "robot" / "meta" / "info.json").read_text())["features"]


class ToyEnv:
    """Images of the dataset's cameras and its state size; success iff the first action's a[0] > 0."""

    def __init__(self, root: Path, cameras: Sequence[str], image_size: int) -> None:
        features = _features(root)
        self.cameras, self.size, self.log = tuple(cameras), image_size, root / "env_log.jsonl"
        self.state_dim = features["observation.state"]["shape"][0]
        self.action_space = SimpleNamespace(shape=tuple(features["action"]["shape"]))
        self.seed = self.steps = 0

    def _obs(self) -> dict[str, Any]:
        images = {
            c: np.full((self.size, self.size, 3), 40 * i + self.seed, np.uint8)
            for i, c in enumerate(self.cameras)
        }
        return {"images": images, "state": np.full(self.state_dim, 0.1 * self.seed, np.float32)}

    def reset(self, *, seed: int, options: dict | None = None) -> Any:
        self.seed, self.steps = seed, 0
        return self._obs(), {"success": False}

    def step(self, action: Any) -> Any:
        self.steps += 1
        success = self.steps == 1 and float(action[0]) > 0
        if self.steps == 1:
            with open(self.log, "a") as f:
                f.write(json.dumps({"seed": self.seed, "a0": float(action[0]), "success": success}) + "\n")
        return self._obs(), float(success), success, False, {"success": success}

    def close(self) -> None:
        """Nothing to free."""


def make_toy_env(task: str, cameras: Sequence[str], image_size: int, *, root: Path) -> ToyEnv:
    """The toy benchmark's env factory (module level: spawned workers unpickle it)."""
    assert task == TASK
    return ToyEnv(root, cameras, image_size)


class ToyBenchmark(Benchmark):
    """The toy benchmark at its root: a synthetic robot dataset, four evaluation seeds of one task."""

    def ensure_data(self, progress: bool = True) -> None:
        from framework.data.synthetic import write_synthetic_dataset
        from framework.data.synthetic.config import SyntheticDataConfig

        if not (self.root / "robot" / "meta" / "info.json").is_file():
            synthetic = SyntheticDataConfig(
                num_tasks=1,
                episodes_per_task=2,
                min_length=12,
                max_length=14,
                image_size=16,
                use_videos=False,
            )
            write_synthetic_dataset(self.root / "robot", synthetic)
        (self.root / "benchmark.json").write_text(json.dumps({"benchmark": "toy_reach"}))

    @property
    def image_size(self) -> int:
        return 16

    @property
    def fps(self) -> int:
        return 20

    def eval_episodes(self, demos, tasks, episodes, max_steps, eval_seed, videos_per_task, split="all"):
        if tasks is not None and list(tasks) != [TASK]:
            raise InvalidInputError(f"eval.tasks: the toy benchmark has only {TASK!r}")
        return [
            EvalEpisode(
                TASK,
                seed,
                i,
                "reach",
                {},
                0,
                max_steps or MAX_STEPS,
                noise_seed(seed, TASK, eval_seed),
                i < videos_per_task,
            )
            for i, seed in enumerate(SEEDS[:episodes])
        ]

    def eval_demo_root(self, demos: str) -> Path:
        return self.root / "robot"

    def training_pairs(self, demos: str) -> tuple[Path, Path]:
        return self.root / "robot", self.root / "robot"

    def env_factory(self) -> Any:
        return functools.partial(make_toy_env, root=self.root)

    def env_cameras(self, policy_cameras: Sequence[str], run_dir: Path) -> tuple[str, ...]:
        return tuple(str(c) for c in policy_cameras)

    @classmethod
    def info(cls) -> dict[str, Any]:
        return {"tasks": [{"name": TASK, "max_steps": MAX_STEPS}], "eval_seeds": list(SEEDS)}

    @classmethod
    def print_info(cls, info: dict[str, Any]) -> None:
        print(f"toy_reach: task {TASK}, seeds {info['eval_seeds']}")


class ToyBenchmarkConfig(BenchmarkConfig):
    """``data.benchmark: {type: toy_reach}``."""

    def default_root(self, output_dir: str) -> str:
        return f"{output_dir}/datasets/toy_reach"

    def training_datasets(self, root: str) -> tuple[str, str | None]:
        return f"{root}/robot", None

    def root_of(self, dataset: str) -> str:
        return str(Path(dataset).parent)


ToyBenchmarkConfig.benchmark_class = ToyBenchmark
BENCHMARKS.add("toy_reach", ToyBenchmarkConfig)  # the same class again (a spawned worker re-imports): no-op
