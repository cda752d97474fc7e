"""Tiny runs on a generated tabletop benchmark, and environments that fail on purpose.

The env factories are module-level functions (bound with ``functools.partial``) so that spawned worker
processes can unpickle them.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import yaml

TASK = "press_button"
GENERATION = dict(tasks=(TASK,), episodes=1, eval_seeds=2, image_size=32, vcodec="h264")


def generate_benchmark(root: Path, **settings: Any) -> Path:
    """The tiny benchmark (one task, one training pair, two evaluation seeds, 32 px) at ``root``."""
    from framework.benchmarks.tabletop.generate import GenerationConfig, generate

    generate(GenerationConfig(**{**GENERATION, **settings}), root, progress=False)
    return root


def train_tiny_run(bench: Path, run_dir: Path, method: dict[str, Any], **evaluation: Any) -> Path:
    """Train a tiny-backbone ``method`` on ``bench`` for 2 steps into ``run_dir``; ``evaluation`` -> eval:."""
    from framework.config.loader import load_experiment
    from framework.training.loop import train

    config = {
        "name": f"tiny_eval_{method['type']}",
        "output_dir": str(run_dir.parent / "outputs"),
        "backbone": {"type": "gr00t_n15", "size": "tiny", "tune_llm": True},
        "method": method,
        "data": {
            "dataset": str(bench / "robot"),
            "benchmark": {
                "type": "tabletop",
                "split": None,
                "tasks": [TASK],
                "episodes": GENERATION["episodes"],
                "eval_seeds": GENERATION["eval_seeds"],
                "image_size": GENERATION["image_size"],
                "vcodec": "h264",
            },
            "num_workers": 0,
            "demo_cache_dir": str(run_dir.parent / "demo_cache"),
        },
        "train": {
            "steps": 2,
            "batch_size": 2,
            "warmup_steps": 0,
            "log_every": 1,
            "checkpoint_every": 2,
            "device": "cpu",
        },
        "eval": {"device": "cpu", **evaluation},
    }
    path = run_dir.parent / f"{run_dir.name}.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    (run,) = load_experiment(path)
    train(run, run_dir, progress=False)
    return run_dir


class FaultyEnv:
    """A tabletop env whose ``step`` fails on one reset seed: raises, or kills the worker process."""

    def __init__(self, env: Any, seed: int, how: str) -> None:
        self.env, self.bad_seed, self.how = env, seed, how
        self.armed = False

    def reset(self, *, seed: int, options: dict | None = None) -> Any:
        """Reset; arm the failure when ``seed`` is the bad one."""
        self.armed = seed == self.bad_seed
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> Any:
        """Step, or fail as configured."""
        if self.armed and self.how == "exit":
            os._exit(3)
        if self.armed:
            raise RuntimeError("mjWARN_BADQACC: simulation is unstable (injected)")
        return self.env.step(action)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)


def faulty_env(task: str, cameras: Any, image_size: int, *, seed: int, how: str) -> FaultyEnv:
    """``make_env`` for :func:`framework.evaluation.evaluate`: the tabletop env failing on ``seed``."""
    from framework.benchmarks.tabletop.benchmark import make_env

    return FaultyEnv(make_env(task, cameras, image_size), seed, how)


class FakeEnv:
    """A simulator-free stand-in: success after ``2 + seed % 4`` steps for even seeds, never for odd ones.

    Observations are images per camera and a 9-D state; ``die_on`` kills the worker process at the first
    step of that seed (``os._exit``; -1: of every seed).
    """

    def __init__(self, cameras: Any, image_size: int, die_on: int | None, hang_on: int | None = None) -> None:
        import numpy as np

        self.cameras, self.size, self.die_on, self.hang_on = tuple(cameras), image_size, die_on, hang_on
        self.action_space = type("Box", (), {"shape": (7,)})()
        self._np = np
        self.seed, self.steps = 0, 0

    def _obs(self, render: bool = True) -> dict[str, Any]:
        np = self._np
        obs = {"state": np.full(9, self.steps, np.float32)}
        if render:
            image = np.full((self.size, self.size, 3), (self.seed + self.steps) % 256, np.uint8)
            obs["images"] = {c: image for c in self.cameras}
        return obs

    def reset(self, *, seed: int, options: dict | None = None) -> Any:
        """Start an episode of ``seed``."""
        self.seed, self.steps = seed, 0
        return self._obs(), {"success": False}

    def step(self, action: Any, *, render: bool = True) -> Any:
        """One step (images only with ``render``, as TabletopEnv); succeeds per the class rule."""
        if self.die_on in (self.seed, -1):
            time.sleep(0.2)  # dies while the main process waits for the reply, not before it waits
            os._exit(5)
        if self.hang_on == self.seed:  # a simulator that never returns
            time.sleep(3600)
        self.steps += 1
        success = self.seed % 2 == 0 and self.steps >= 2 + self.seed % 4
        return self._obs(render), float(success), success, False, {"success": success}

    def close(self) -> None:
        """Nothing to free."""


def fake_env(
    task: str, cameras: Any, image_size: int, *, die_on: int | None = None, hang_on: int | None = None
) -> FakeEnv:
    """``make_env`` building a :class:`FakeEnv` (``hang_on``: the first step of that seed never returns)."""
    return FakeEnv(cameras, image_size, die_on, hang_on)


def write_seed_benchmark(
    root: Path, seeds: list[dict[str, Any]], image_size: int, cameras: Any, evaluation: dict[str, Any]
) -> Path:
    """``root`` as a benchmark of evaluation seeds only, and a ``no_demo`` run directory that evaluates it.

    Args:
        root: Where ``benchmark.json`` and ``eval/seeds.json`` go (no datasets: the stand-in policies of the
            tests read no demo).
        seeds: ``{"task", "seed", "initial_state"}`` per seed, task by task; instruction, demo camera, index
            and the seen split are filled in (every task counts as trained on: ``split`` null).
        image_size: The benchmark's image size.
        cameras: Env camera names of the run, in its order.
        evaluation: The run's ``eval:`` block.

    Returns:
        The run directory (``root/../run``).
    """
    import json

    from framework.benchmarks.tabletop.tasks import TASKS

    entries, counts = [], {}
    for seed in seeds:
        index = counts[seed["task"]] = counts.get(seed["task"], -1) + 1
        spec = TASKS[seed["task"]]
        entries.append(
            {
                "split": "seen",
                "instruction": spec.instruction,
                "index": index,
                "demo_camera": spec.demo_camera,
                "demos": {"gr1": index, "panda": index},
                **seed,
            }
        )
    generation = {"tasks": list(counts), "split": None, "image_size": image_size, "fps": 20}
    (root / "eval").mkdir(parents=True)
    (root / "benchmark.json").write_text(json.dumps({"benchmark": "tabletop", "generation": generation}))
    (root / "eval" / "seeds.json").write_text(json.dumps({"benchmark": "tabletop", "seeds": entries}))
    run = root.parent / "run"
    run.mkdir()
    config = {
        "name": "stand_in",
        "output_dir": str(root.parent),
        "backbone": {"type": "gr00t_n15", "size": "tiny"},
        "method": {"type": "no_demo"},
        "data": {"dataset": str(root / "robot"), "cameras": [f"observation.images.{c}" for c in cameras]},
        "eval": {"device": "cpu", **evaluation},
    }
    (run / "config.yaml").write_text(yaml.safe_dump(config))
    return run


def stand_in_policy(
    policy: Any, normalizer: Any, cameras: Any, state_dim: int, action_dim: int, seed: int = 0
) -> Any:
    """A :class:`~framework.inference.BatchedPolicy` around a stand-in ``policy`` module, with the
    checkpoint ``meta`` that :func:`framework.evaluation.evaluate` reads."""
    from framework.inference import BatchedPolicy

    batched = BatchedPolicy(policy, normalizer, "observation.state", "action", embodiment_id=0, seed=seed)
    batched.meta = {
        "step": 0,
        "cameras": [f"observation.images.{c}" for c in cameras],
        "state_dim": state_dim,
        "action_dim": action_dim,
    }
    return batched
