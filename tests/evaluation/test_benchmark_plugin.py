"""A third benchmark registered from this test module: ``dcvla train`` makes its data through it and
``dcvla eval`` rolls a trained policy out in its environment, with no change to either command.

The toy benchmark ("toy_reach") is a synthetic LeRobot dataset (``framework.data.synthetic``) plus a
simulator-free environment whose verdict depends on the action it receives: an episode succeeds at its
first step when the policy's first action component is positive, else it times out after ``MAX_STEPS``.
The environment logs what it received, so the test checks the evaluation records against the
environment's own account, not against the evaluation code.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import yaml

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
                False,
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


def test_a_benchmark_registered_from_a_test_module_trains_and_evaluates_through_the_cli(
    tmp_path: Path, capsys: Any
) -> None:
    from framework.cli import main

    assert main(["benchmark", "info", "toy_reach", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["eval_seeds"] == list(SEEDS)
    experiment = {
        "name": "toy",
        "output_dir": str(tmp_path / "outputs"),
        "backbone": {"type": "gr00t_n15", "size": "tiny", "tune_llm": True},
        "method": {"type": "no_demo"},
        "data": {"benchmark": {"type": "toy_reach"}, "num_workers": 0},
        "train": {"steps": 2, "batch_size": 2, "warmup_steps": 0, "log_every": 1, "device": "cpu"},
        "eval": {"device": "cpu", "workers": 2, "executed_steps": 2},
    }
    path = tmp_path / "toy.yaml"
    path.write_text(yaml.safe_dump(experiment, sort_keys=False))
    run = tmp_path / "run"
    assert main(["train", str(path), "--out", str(run), "--no-progress"]) == 0
    root = tmp_path / "outputs" / "datasets" / "toy_reach"
    assert (root / "robot" / "meta" / "info.json").is_file()  # the benchmark made its data
    assert main(["eval", str(run), "--no-progress"]) == 0
    records = [json.loads(line) for line in (run / "eval" / "episodes.jsonl").read_text().splitlines()]
    logged = {e["seed"]: e for e in map(json.loads, (root / "env_log.jsonl").read_text().splitlines())}
    assert sorted(r["seed"] for r in records) == sorted(logged) == list(SEEDS)
    for record in records:  # the records are the environment's verdicts on the actions it received
        truth = logged[record["seed"]]
        assert record["success"] == truth["success"] == (truth["a0"] > 0)
        assert record["steps"] == (1 if truth["success"] else MAX_STEPS)
        assert record["failure"] == (None if truth["success"] else "timeout")
    summary = json.loads((run / "eval" / "summary.json").read_text())
    assert summary["episodes"] == len(SEEDS)
    assert summary["successes"] == sum(e["success"] for e in logged.values())

    # the closed-loop demo-use probe: the same episodes with swapped demos, into their own folder; a policy
    # without a demo (same noise seeds) does exactly what it did with the right ones
    assert main(["eval", str(run), "--swapped-demos", "--no-progress"]) == 0
    swapped = json.loads((run / "eval_swapped_demos" / "summary.json").read_text())
    assert swapped["settings"]["swapped_demos"] is True and "swapped_demos" not in summary["settings"]
    assert json.loads((run / "eval" / "summary.json").read_text()) == summary  # the tables' eval is untouched
    capsys.readouterr()
    assert main(["analyze", "demo-use", str(run), "--episodes", "2", "--json"]) == 0
    (use,) = json.loads(capsys.readouterr().out)
    loop = use["closed_loop"]
    assert loop["right"]["episodes"] == loop["swapped"]["episodes"] == len(SEEDS)
    assert loop["right"]["successes"] == summary["successes"] == loop["swapped"]["successes"]
    assert loop["difference"] == 0.0


def test_a_run_saved_with_the_old_tabletop_key_is_the_same_finished_run(
    no_demo_run: Path, tmp_path: Path
) -> None:
    """A run directory written before benchmarks were plugins (``data.tabletop`` in its config.yaml) is
    found finished by the same experiment in today's form, not refused as a different config."""
    from framework.config.loader import load_experiment
    from framework.training.loop import train
    from tests.evaluation.conftest import copy_run

    old = copy_run(no_demo_run, tmp_path / "old_run")
    saved = yaml.safe_load((old / "config.yaml").read_text())
    benchmark = saved["data"].pop("benchmark")
    assert benchmark.pop("type") == "tabletop"
    saved["data"]["tabletop"] = benchmark
    (old / "config.yaml").write_text(yaml.safe_dump(saved, sort_keys=False))
    (run,) = load_experiment(no_demo_run.parent / f"{no_demo_run.name}.yaml")
    result = train(run, old, resume=True, progress=False)
    assert result.step == 2 and result.run_dir == old
