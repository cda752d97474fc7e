"""The tabletop benchmark as a registered benchmark (``data.benchmark: {type: tabletop, ...}``).

:class:`TabletopBenchmarkConfig` holds the generation settings of an experiment file; it places the
benchmark in ``<output_dir>/datasets/tabletop_<settings>/`` (one directory per setting) with the layout of
:mod:`framework.benchmarks.tabletop.files`. :class:`TabletopBenchmark` is a generated benchmark on disk: it
generates what is missing, lists the evaluation seeds of ``eval/seeds.json`` (seen and unseen) and runs
them in the Panda :class:`~framework.benchmarks.tabletop.env.TabletopEnv`. Importing this module starts no
simulator (robosuite is imported by the environment, in the evaluation workers).
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from framework.benchmarks.tabletop.expert_table import expert_table, print_expert_table
from framework.benchmarks.tabletop.files import (
    ENV_CAMERAS,
    EVAL_DEMOS,
    MANIFEST,
    ROBOT_SET,
    SEEDS_FILE,
    TRAINING_DEMOS,
)
from framework.benchmarks.tabletop.info import benchmark_info, print_benchmark_info
from framework.core.benchmark import (
    Benchmark,
    BenchmarkConfig,
    EnvFactory,
    EvalEpisode,
    check_eval_split,
    noise_seed,
    read_json_object,
)
from framework.core.errors import InvalidInputError, did_you_mean
from framework.core.registry import BENCHMARKS

log = logging.getLogger(__name__)

SEED_FIELDS = {
    "task": str,
    "instruction": str,
    "index": int,
    "seed": int,
    "demos": dict,
    "initial_state": dict,
}


@BENCHMARKS.register("tabletop")
class TabletopBenchmarkConfig(BenchmarkConfig):
    """The simulated tabletop benchmark, generated on first use (``dcvla data generate tabletop``).

    ``data.dataset`` is then ``<dir>/robot`` (the Panda training set; default: :meth:`default_root`), the
    paired GR1 demos ``<dir>/demos_gr1``, the evaluation seeds and their demos ``<dir>/eval``.
    """

    # train on its seen tasks; eval seeds for its unseen tasks and held-out seeds of its seen ones (None: all)
    split: str | None = "real_world"
    tasks: list[str] | None = None  # restrict to these tasks (None: every task of the split)
    episodes: int = Field(10, ge=1)  # Panda training episodes per training task (each with a GR1 demo)
    eval_seeds: int = Field(5, ge=0)  # evaluation seeds per task (unseen tasks and held-out seen-task seeds)
    image_size: int = Field(128, ge=16)  # square camera images, pixels
    seed: int = 0  # generation seed: same seed, same datasets
    workers: int = Field(1, ge=1)  # parallel generation processes (rendering dominates; 2 give ~1.5x)
    vcodec: Literal["libsvtav1", "h264"] = "libsvtav1"  # video codec of the datasets
    # debugging switch: the state also holds every object's position and joint positions (in training and
    # at evaluation), to tell a vision failure from a control failure (docs/learning.md)
    privileged_state: bool = False

    def default_root(self, output_dir: str) -> str:
        """``<output_dir>/datasets/tabletop_<settings>``: one directory per generation setting.

        Split, tasks, episodes, eval seeds, image size, seed and codec name it, so that experiments with
        different settings never share (and never refuse) a directory.
        """
        parts = [self.split or "all", f"{self.episodes}ep", f"{self.eval_seeds}eval", f"{self.image_size}px"]
        if self.seed:
            parts.append(f"seed{self.seed}")
        if self.vcodec != "libsvtav1":
            parts.append(self.vcodec)
        if self.privileged_state:
            parts.append("privileged")
        if self.tasks:
            parts.append(hashlib.sha1(",".join(self.tasks).encode()).hexdigest()[:8])
        return f"{output_dir}/datasets/tabletop_{'_'.join(parts)}"

    def training_datasets(self, root: str) -> tuple[str, str | None]:
        """``(<root>/robot, <root>/demos_gr1 | demos_panda)``."""
        return os.path.join(root, ROBOT_SET), os.path.join(root, TRAINING_DEMOS[self.demos])

    def root_of(self, dataset: str) -> str:
        """The parent of the Panda training set ``<root>/robot``."""
        return os.path.dirname(str(dataset).rstrip("/"))

    @model_validator(mode="after")
    def _known(self) -> TabletopBenchmarkConfig:
        from framework.benchmarks.tabletop.splits import SPLITS
        from framework.benchmarks.tabletop.tasks import TASKS

        if self.split is not None and self.split not in SPLITS:
            raise ValueError(f"unknown split {self.split!r}; known: {', '.join(SPLITS)}")
        unknown = [t for t in self.tasks or [] if t not in TASKS]
        if unknown:
            raise ValueError(f"unknown tasks {unknown}; known: {', '.join(TASKS)}")
        return self


def make_env(task: str, cameras: Sequence[str], image_size: int, privileged_state: bool = False) -> Any:
    """A Panda :class:`~framework.benchmarks.tabletop.env.TabletopEnv` (the evaluation workers' env).

    ``privileged_state``: the benchmark was generated with object state in the robot state (a debugging
    switch, ``generation.privileged_state`` of its manifest), so the policy expects it.
    """
    from framework.benchmarks.tabletop.env import TabletopEnv

    return TabletopEnv(
        task, robot="panda", cameras=tuple(cameras), image_size=image_size, privileged_state=privileged_state
    )


class TabletopBenchmark(Benchmark):
    """A tabletop benchmark directory: its generation settings (``benchmark.json``) and seeds."""

    config: TabletopBenchmarkConfig

    def ensure_data(self, progress: bool = True) -> None:
        """Generate the benchmark into :attr:`root` unless its Panda training set is there."""
        if (self.root / ROBOT_SET / "meta" / "info.json").is_file():
            return
        from framework.benchmarks.tabletop.generate import GenerationConfig, generate
        from framework.benchmarks.tabletop.splits import generation_tasks

        spec = self.config
        generation = GenerationConfig(
            tasks=generation_tasks(spec.split, spec.tasks),
            split=spec.split,
            episodes=spec.episodes,
            eval_seeds=spec.eval_seeds,
            image_size=spec.image_size,
            seed=spec.seed,
            vcodec=spec.vcodec,
            privileged_state=spec.privileged_state,
        )
        log.info("generating the tabletop benchmark (%s) in %s", spec.split or "all tasks", self.root)
        generate(generation, self.root, workers=spec.workers, progress=progress)

    @functools.cached_property
    def generation(self) -> dict[str, Any]:
        """``benchmark.json``'s ``generation`` (the settings it was generated with)."""
        hint = (
            "dcvla eval needs a run trained on a generated tabletop benchmark (dcvla data generate tabletop)"
        )
        generation = read_json_object(self.root / MANIFEST, hint).get("generation")
        if not isinstance(generation, dict) or not isinstance(generation.get("image_size"), int):
            raise InvalidInputError(f"{self.root / MANIFEST}: expected generation.image_size (int)")
        return generation

    @functools.cached_property
    def seeds(self) -> list[dict[str, Any]]:
        """``eval/seeds.json``'s ``seeds``, each with its ``split`` (``"seen"`` | ``"unseen"``).

        Raises:
            InvalidInputError: A missing or malformed file, naming the file and key.
        """
        path = self.root / SEEDS_FILE
        seeds = read_json_object(
            path, "the benchmark has no evaluation seeds (dcvla data generate tabletop)"
        ).get("seeds")
        if not isinstance(seeds, list):
            raise InvalidInputError(f"{path}: expected a 'seeds' list")
        for i, entry in enumerate(seeds):
            bad = [
                k
                for k, t in SEED_FIELDS.items()
                if not isinstance(entry, dict) or not isinstance(entry.get(k), t)
            ]
            if bad:
                raise InvalidInputError(
                    f"{path}: seeds[{i}] lacks or mistypes {bad} (expected "
                    + ", ".join(f"{k}: {t.__name__}" for k, t in SEED_FIELDS.items())
                    + ")"
                )
        for entry in seeds:  # seeds.json written before seen tasks had seeds has no split: from the settings
            entry.setdefault("split", self.split_of(entry["task"]))
        return seeds

    @property
    def image_size(self) -> int:
        """``generation.image_size`` of the manifest."""
        return int(self.generation["image_size"])

    @property
    def fps(self) -> int:
        """``generation.fps`` of the manifest (20 when absent)."""
        return int(self.generation.get("fps", 20))

    @property
    def tasks(self) -> list[str]:
        """Tasks with evaluation seeds, in the order of ``seeds.json``."""
        return list(dict.fromkeys(s["task"] for s in self.seeds))

    @property
    def trained_tasks(self) -> list[str]:
        """Tasks with training episodes: the split's seen tasks among the generated ones, or all of them."""
        from framework.benchmarks.tabletop.splits import trained_tasks

        g = self.generation
        return list(trained_tasks(g.get("split"), list(g.get("tasks") or [])))

    def split_of(self, task: str) -> str:
        """``"seen"`` for a task the benchmark trains on, else ``"unseen"``."""
        return "seen" if task in self.trained_tasks else "unseen"

    def generate_command(self) -> str:
        """The ``dcvla data generate tabletop`` command of this benchmark's settings (rerun: completes it)."""
        from framework.benchmarks.tabletop.generate import DEFAULT_SETTINGS
        from framework.benchmarks.tabletop.splits import generation_tasks

        g = self.generation
        parts = ["dcvla data generate tabletop"]
        if g.get("split") is not None:
            parts.append(f"--split {g['split']}")
        tasks = list(g.get("tasks") or [])
        if tasks and tasks != list(generation_tasks(g.get("split"), None)):
            parts.append("--tasks " + " ".join(tasks))
        for key in ("episodes", "eval_seeds", "image_size", "seed", "max_attempts", "vcodec"):
            if g.get(key, DEFAULT_SETTINGS[key]) != DEFAULT_SETTINGS[key]:
                parts.append(f"--{key.replace('_', '-')} {g[key]}")
        if g.get("privileged_state"):
            parts.append("--privileged-state")
        parts.append(f"--out {self.root}")
        return " ".join(parts)

    def eval_episodes(
        self,
        demos: str,
        tasks: Sequence[str] | None,
        episodes: int | None,
        max_steps: int | None,
        eval_seed: int,
        videos_per_task: int,
        split: str = "all",
    ) -> list[EvalEpisode]:
        """The seeds of ``eval/seeds.json`` (see :meth:`Benchmark.eval_episodes`).

        Raises:
            InvalidInputError: A task without evaluation seeds, or a split without any (a benchmark generated
                before seen tasks had seeds: the message gives the command that adds them).
        """
        from framework.benchmarks.tabletop.tasks import get_task

        check_eval_split(split)
        available = [t for t in self.tasks if split == "all" or self.split_of(t) == split]
        lacking = [t for t in self.trained_tasks if t not in self.tasks]
        if lacking and split in ("seen", "all"):
            hint = (
                f"{self.root / SEEDS_FILE}: no evaluation seeds for the seen (training) task(s) "
                f"{', '.join(lacking)}: the benchmark was generated before seen tasks got held-out seeds. "
                "Add them (the training episodes are kept, the existing seeds stay the same): "
                + self.generate_command()
            )
            if split == "seen" and not available:
                raise InvalidInputError(hint)
            log.warning("%s", hint)
        if not available and tasks is None:
            raise InvalidInputError(f"{self.root / SEEDS_FILE}: no evaluation seeds of split {split!r}")
        chosen = list(available if tasks is None else tasks)
        for task in chosen:
            if task not in available:
                where = "" if split == "all" else f" of split {split!r}"
                raise InvalidInputError(
                    f"eval.tasks: {task!r} has no evaluation seeds{where} in {self.root / SEEDS_FILE}"
                    f"{did_you_mean(task, available)}; tasks with seeds: {', '.join(available) or '(none)'}"
                )
        key = EVAL_DEMOS[demos][1]
        out = []
        for task in chosen:
            entries = sorted((s for s in self.seeds if s["task"] == task), key=lambda s: s["index"])
            if episodes is not None and episodes > len(entries):
                log.warning(
                    "%s: %d evaluation seeds asked, the benchmark has %d", task, episodes, len(entries)
                )
            for entry in entries[:episodes]:
                if not isinstance(entry["demos"].get(key), int):
                    raise InvalidInputError(
                        f"{self.root / SEEDS_FILE}: seed {entry['seed']} lacks demos.{key}"
                    )
                out.append(
                    EvalEpisode(
                        task=task,
                        seed=entry["seed"],
                        seed_index=entry["index"],
                        instruction=entry["instruction"],
                        initial_state=entry["initial_state"],
                        demo_episode=entry["demos"][key],
                        max_steps=max_steps or get_task(task).max_steps,
                        noise_seed=noise_seed(entry["seed"], task, eval_seed),
                        record_video=entry["index"] < videos_per_task,
                        split=entry["split"],
                    )
                )
        return out

    def acted_object(self, task: str) -> str:
        """The first object of the task's target region (the block, button or can it acts on)."""
        from framework.benchmarks.tabletop.tasks import get_task

        return get_task(task).target[0]

    def eval_demo_root(self, demos: str) -> Path:
        """``eval/demos_gr1`` (``"cross"``) or ``eval/demos_panda`` (``"same"``)."""
        return self.root / EVAL_DEMOS[demos][0]

    def training_pairs(self, demos: str) -> tuple[Path, Path]:
        """``(robot, demos_gr1 | demos_panda)``."""
        return self.root / ROBOT_SET, self.root / TRAINING_DEMOS[demos]

    def env_factory(self) -> EnvFactory:
        """:func:`make_env`, with the object state in the robot state when the benchmark was made so."""
        if self.generation.get("privileged_state"):
            return functools.partial(make_env, privileged_state=True)
        return make_env

    def env_cameras(self, policy_cameras: Sequence[str], run_dir: Path) -> tuple[str, ...]:
        """``observation.images.front`` -> ``front``.

        Raises:
            InvalidInputError: A training camera the env does not have.
        """
        names = tuple(str(c).rsplit(".", 1)[-1] for c in policy_cameras)
        unknown = [c for c, n in zip(policy_cameras, names, strict=True) if n not in ENV_CAMERAS]
        if unknown or not names:
            raise InvalidInputError(
                f"{run_dir}: the policy was trained on cameras {list(policy_cameras)}; the tabletop env "
                f"renders {', '.join(ENV_CAMERAS)} (as observation.images.<name>), so {unknown or 'none'} "
                "cannot be fed"
            )
        return names

    info = staticmethod(benchmark_info)  # dcvla benchmark info --json
    print_info = staticmethod(print_benchmark_info)  # dcvla benchmark info
    expert_table = staticmethod(expert_table)  # dcvla benchmark experts tabletop --json
    print_expert_table = staticmethod(print_expert_table)  # dcvla benchmark experts tabletop


TabletopBenchmarkConfig.benchmark_class = TabletopBenchmark
