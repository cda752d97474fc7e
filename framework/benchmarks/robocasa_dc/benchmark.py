"""RoboCasa-DC as a registered benchmark (``data.benchmark: {type: robocasa_dc, split: ..., demos: ...}``).

The data is downloaded and merged, not generated (``docs/robocasa.md``, "Data layout")::

    <root>/<split>_same/panda     the split's seen tasks, every trajectory (same-embodiment setting)
    <root>/<split>_cross/panda    the split's seen tasks, the Panda episodes paired with a GR-1 demo
    <root>/<split>_cross/gr1      their paired GR-1 demos (+ meta/pairing.json)
    <root>/eval/demos_<panda|gr1>/<Task>/seed_<seed:03d>.mp4   one demo per evaluation seed

so the split and the demo kind place the training data, and a grid can cross them. The environment is
RoboCasa v0.2 in its own Python environment (it pins numpy 1.23 and mujoco 3.2.6): an evaluation is
``dcvla serve`` plus ``scripts/robocasa_client.py`` (:meth:`RoboCasaBenchmark.external_evaluation` gives
the commands, which ``dcvla eval`` prints for a RoboCasa-DC run), and the client writes the records in
``dcvla eval``'s format. Nothing here imports robocasa.
"""

from __future__ import annotations

import functools
import shlex
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import model_validator

from framework.benchmarks.robocasa_dc.info import benchmark_info, print_benchmark_info
from framework.benchmarks.robocasa_dc.splits import EVAL_SEEDS, SPLITS
from framework.benchmarks.robocasa_dc.tasks import TASKS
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

DATA_DOCS = "docs/robocasa.md"  # where the data layout and the download / merge commands are
ROBOT_SET = "panda"  # the policy's training set of a setting
DEMO_SET = "gr1"  # the paired GR-1 demos of a cross-embodiment setting
EVAL_DEMOS = {"cross": "eval/demos_gr1", "same": "eval/demos_panda"}  # demo kind -> evaluation demo videos


@BENCHMARKS.register("robocasa_dc")
class RoboCasaBenchmarkConfig(BenchmarkConfig):
    """RoboCasa-DC (paper §4): 24 RoboCasa v0.2 kitchen tasks, two splits, same- or cross-embodiment demos."""

    split: str = "category_balanced"  # category_balanced | precision_sensitive | all_tasks (Table 3)
    root: str = "/data/robocasa_dc"  # where the merged datasets and the evaluation demos were put
    # the RoboCasa v0.2 environment's interpreter, shown in the evaluation commands (None: a placeholder)
    python: str | None = None

    def default_root(self, output_dir: str) -> str:
        """``root`` (the data is downloaded there, not generated under ``output_dir``)."""
        return self.root

    def training_datasets(self, root: str) -> tuple[str, str | None]:
        """``(<root>/<split>_<demos>/panda, <root>/<split>_cross/gr1 or None: the Panda's own episodes)``."""
        setting = f"{root}/{self.split}_{self.demos}"
        return f"{setting}/{ROBOT_SET}", (f"{setting}/{DEMO_SET}" if self.demos == "cross" else None)

    def root_of(self, dataset: str) -> str:
        """``<root>`` of ``<root>/<setting>/panda``."""
        return str(Path(dataset).parent.parent)

    @model_validator(mode="after")
    def _known(self) -> RoboCasaBenchmarkConfig:
        if self.split not in SPLITS:
            raise ValueError(
                f"unknown split {self.split!r}{did_you_mean(self.split, SPLITS)}; known: {', '.join(SPLITS)}"
            )
        return self


class RoboCasaBenchmark(Benchmark):
    """RoboCasa-DC data at a root; its episodes run in RoboCasa's own environment (the client)."""

    config: RoboCasaBenchmarkConfig

    @property
    def training_set(self) -> Path:
        """The setting's Panda training set."""
        return Path(self.config.training_datasets(str(self.root))[0])

    def ensure_data(self, progress: bool = True) -> None:
        """Check that the setting's training set is there (it cannot be generated).

        Raises:
            InvalidInputError: It is missing; the message points at the download and merge commands.
        """
        if not (self.training_set / "meta" / "info.json").is_file():
            raise InvalidInputError(
                f"{self.training_set}: missing; RoboCasa-DC's data is downloaded and merged with dcvla data "
                f"merge, not generated ({DATA_DOCS}, 'Data layout'); or set data.benchmark.root"
            )

    @functools.cached_property
    def training_info(self) -> dict[str, Any]:
        """The training set's ``meta/info.json`` (read once)."""
        return read_json_object(self.training_set / "meta" / "info.json", f"see {DATA_DOCS}, 'Data layout'")

    @property
    def image_size(self) -> int:
        """The training set's first camera's height (the client resizes RoboCasa's renders to it)."""
        features = self.training_info.get("features", {})
        shapes = [f["shape"] for f in features.values() if f.get("dtype") in ("video", "image")]
        if not shapes:
            raise InvalidInputError(f"{self.training_set / 'meta' / 'info.json'}: no camera feature")
        return int(shapes[0][0])

    @property
    def fps(self) -> int:
        """The training set's ``fps`` (RoboCasa controls at 20 Hz)."""
        return int(self.training_info.get("fps", 20))

    def tasks_of(self, split: str) -> list[str]:
        """The evaluation tasks of ``split`` (``"unseen"``: held out; ``"seen"``: trained; ``"all"``)."""
        spec = SPLITS[self.config.split]
        unseen, seen = list(spec.unseen), list(spec.seen)
        if not unseen:  # all_tasks: every task is trained and evaluated on held-out seeds
            return seen if split in ("seen", "all") else []
        return {"unseen": unseen, "seen": seen, "all": seen + unseen}[split]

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
        """The split's tasks x the 50 evaluation seeds (``EVAL_SEEDS``); each demo is a file per seed.

        Raises:
            InvalidInputError: A task that is not one of the split's evaluation tasks.
        """
        check_eval_split(split)
        available = self.tasks_of(split)
        for task in tasks or []:
            if task not in available:
                raise InvalidInputError(
                    f"eval.tasks: {task!r} is not a {split} task of split {self.config.split!r}"
                    f"{did_you_mean(task, available)}; its tasks: {', '.join(available) or '(none)'}"
                )
        unseen = set(SPLITS[self.config.split].unseen)
        return [
            EvalEpisode(
                task=task,
                seed=seed,
                seed_index=i,
                instruction="",  # RoboCasa makes each episode's instruction (ep_meta.lang) at reset
                initial_state={},
                demo_episode=seed,  # <root>/eval/demos_<kind>/<task>/seed_<seed:03d>.mp4
                max_steps=max_steps or TASKS[task].horizon,
                noise_seed=noise_seed(seed, task, eval_seed),
                record_video=i < videos_per_task,
                split="unseen" if task in unseen else "seen",
            )
            for task in (list(tasks) if tasks is not None else available)
            for i, seed in enumerate(EVAL_SEEDS[:episodes])
        ]

    def eval_demo_root(self, demos: str) -> Path:
        """``<root>/eval/demos_gr1`` or ``demos_panda`` (``<Task>/seed_<seed:03d>.mp4`` inside)."""
        return self.root / EVAL_DEMOS[demos]

    def training_pairs(self, demos: str) -> tuple[Path, Path]:
        """``(<setting>/panda, <setting>/gr1)``, or the Panda set twice for its own demos."""
        robot, demo = self.config.training_datasets(str(self.root))
        return Path(robot), Path(demo or robot)

    def external_evaluation(self, run_dir: Path, executed_steps: int, episodes: int | None) -> list[str]:
        """``dcvla serve`` and the RoboCasa client's command for ``run_dir``, on the split's unseen tasks."""
        python = self.config.python or "<robocasa venv>/bin/python"
        client = [
            python,
            "scripts/robocasa_client.py",
            "--run-dir",
            str(run_dir),
            "--demos",
            str(self.eval_demo_root(self.config.demos)),
            "--demo-kind",
            self.config.demos,
            "--tasks",
            *self.tasks_of("unseen" if SPLITS[self.config.split].unseen else "seen"),
            "--episodes",
            str(episodes or len(EVAL_SEEDS)),
            "--executed",
            str(executed_steps),
            "--port",
            "8000",
        ]
        return [f"dcvla serve {shlex.quote(str(run_dir))} --port 8000 &", shlex.join(client)]

    def env_factory(self) -> EnvFactory:
        """Refused: RoboCasa cannot run in this process (see :meth:`external_evaluation`).

        Raises:
            InvalidInputError: Always, naming the client.
        """
        raise InvalidInputError(
            "robocasa_dc: RoboCasa v0.2 runs in its own Python environment; its episodes are run by "
            f"scripts/robocasa_client.py against dcvla serve ({DATA_DOCS})"
        )

    def env_cameras(self, policy_cameras: Sequence[str], run_dir: Path) -> tuple[str, ...]:
        """The camera keys as they are (the client maps RoboCasa's renders to the training keys)."""
        return tuple(str(c) for c in policy_cameras)

    def check_training_data(self, dataset_root: Path, policy_cameras: Sequence[str]) -> None:
        """Nothing to check here: the client resizes RoboCasa's renders to the served policy's size."""

    info = staticmethod(benchmark_info)  # dcvla benchmark info --json
    print_info = staticmethod(print_benchmark_info)  # dcvla benchmark info


RoboCasaBenchmarkConfig.benchmark_class = RoboCasaBenchmark
