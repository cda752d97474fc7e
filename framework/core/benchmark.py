"""The benchmark plugin API: what a benchmark owns and what ``dcvla eval`` asks of it.

A benchmark is two classes (``framework/benchmarks/<name>/benchmark.py``, or a third-party package):

* ``<Name>BenchmarkConfig(BenchmarkConfig)``: a strict pydantic model registered with
  ``@BENCHMARKS.register("<name>")``; experiment files select it with ``data.benchmark.type`` and its fields
  are the benchmark's generation settings. It says where its data lives (:meth:`BenchmarkConfig.default_root`,
  :meth:`BenchmarkConfig.training_datasets`) and builds the benchmark bound to a root (``build(root)``).
* ``<Name>Benchmark(Benchmark)``: the benchmark at one root: it makes or checks its data
  (:meth:`Benchmark.ensure_data`), lists its evaluation episodes, seen and unseen
  (:meth:`Benchmark.eval_episodes`), gives their demos (:meth:`Benchmark.eval_demo_root`) and the
  environment they run in (:meth:`Benchmark.env_factory`), and describes itself (:meth:`Benchmark.info`).

The evaluator (:mod:`framework.evaluation.evaluator`) is generic over benchmarks: it rolls any benchmark's
episodes out through the same workers, batched policy and records. Nothing here imports torch or a simulator.
"""

from __future__ import annotations

import json
import zlib
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal, Protocol

import numpy as np

from framework.core.config import RegisteredConfig
from framework.core.errors import InvalidInputError
from framework.core.registry import BENCHMARKS

MANIFEST = "benchmark.json"  # a benchmark root's manifest; its "benchmark" key names the benchmark
DEFAULT_BENCHMARK = "tabletop"  # the benchmark of a manifest without that key (written before it existed)
SPLITS = ("seen", "unseen", "all")  # what `eval.split` may select


@dataclass(frozen=True)
class EvalEpisode:
    """One evaluation episode: a seed of the benchmark and what conditions the policy on it."""

    task: str  # task name
    seed: int  # the environment's reset seed
    seed_index: int  # index of the seed among its task's evaluation seeds
    instruction: str  # language instruction
    initial_state: dict[str, Any]  # state the episode starts from (``reset(options={"object_state": ...})``)
    demo_episode: int  # episode of the paired demo in the evaluation demo dataset
    max_steps: int  # step limit
    noise_seed: int  # seed of the policy's sampling noise for this episode
    record_video: bool  # write a rollout video of it
    split: str = "unseen"  # "seen": a held-out state of a task the benchmark trains on; "unseen": a new task

    @property
    def key(self) -> tuple[str, int]:
        """``(task, seed_index)``: what identifies the episode in the records."""
        return self.task, self.seed_index


class Env(Protocol):
    """What an evaluation worker needs of an environment (gymnasium's reset / step, plus ``close``).

    ``reset`` returns ``(obs, info)`` and ``step`` ``(obs, reward, terminated, truncated, info)``; ``obs`` is
    ``{"images": {camera: (S, S, 3) uint8}, "state": (D,) float32}`` and ``info["success"]`` a bool.
    ``action_space.shape`` is ``(A,)``.
    """

    action_space: Any

    def reset(self, *, seed: int, options: dict | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start an episode from ``seed`` and ``options["object_state"]`` (the episode's initial state)."""
        ...

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Apply one action."""
        ...

    def close(self) -> None:
        """Free the simulator."""
        ...


class EnvFactory(Protocol):
    """``make_env(task, cameras, image_size)``: one task's environment (picklable: workers are processes)."""

    def __call__(self, task: str, cameras: Sequence[str], image_size: int) -> Env:
        """Build the environment of ``task`` rendering ``cameras`` at ``image_size``."""
        ...


class BenchmarkConfig(RegisteredConfig):
    """Base of a registered benchmark's settings (``data.benchmark`` of an experiment file)."""

    benchmark_class: ClassVar[type[Benchmark]]  # the benchmark these settings build
    demos: Literal["cross", "same"] = (
        "cross"  # demos of training and evaluation: another embodiment's or its own
    )

    @abstractmethod
    def default_root(self, output_dir: str) -> str:
        """The benchmark's directory when ``data.dataset`` does not name it (one per generation setting)."""

    @abstractmethod
    def training_datasets(self, root: str) -> tuple[str, str | None]:
        """``(robot dataset, demo dataset)`` of training under ``root`` (demo None: the robot's own)."""

    @abstractmethod
    def root_of(self, dataset: str) -> str:
        """The benchmark directory that holds the training dataset ``dataset``."""

    def build(self, root: str | Path) -> Benchmark:
        """The benchmark with these settings at ``root``."""
        return self.benchmark_class(self, Path(root))


class Benchmark(ABC):
    """A benchmark at one root directory: its data, its evaluation episodes and their environment.

    Args:
        config: Its settings.
        root: Its directory (``BenchmarkConfig.root_of(data.dataset)``).
    """

    def __init__(self, config: BenchmarkConfig, root: Path) -> None:
        self.config = config
        self.root = Path(root)

    @abstractmethod
    def ensure_data(self, progress: bool = True) -> None:
        """Generate the benchmark's datasets when they are missing (or explain how to get them).

        Raises:
            InvalidInputError: The data is missing and cannot be made here (the message says how to get it).
        """

    @property
    @abstractmethod
    def image_size(self) -> int:
        """Side of every square camera image the environment renders."""

    @property
    @abstractmethod
    def fps(self) -> int:
        """Control frequency (frames per second of the datasets and rollout videos)."""

    @abstractmethod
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
        """The episodes of an evaluation, task-major in seed order.

        Args:
            demos: ``"cross"`` or ``"same"``: which paired demo conditions each episode.
            tasks: Evaluation tasks (None: every task with evaluation seeds of ``split``).
            episodes: The first N seeds per task (None: all).
            max_steps: Step limit of every episode (None: each task's own).
            eval_seed: ``eval.seed``, folded into each episode's noise seed (:func:`noise_seed`).
            videos_per_task: The first this many episodes of each task get a rollout video.
            split: ``"seen"`` (held-out seeds of the training tasks), ``"unseen"`` or ``"all"``.

        Raises:
            InvalidInputError: An unknown task or split, or a task without evaluation seeds.
        """

    @abstractmethod
    def eval_demo_root(self, demos: str) -> Path:
        """The dataset holding the evaluation episodes' demos of kind ``demos``."""

    @abstractmethod
    def training_pairs(self, demos: str) -> tuple[Path, Path]:
        """``(robot dataset, demo dataset)`` of the training pairs of kind ``demos`` (demo length ratios)."""

    @abstractmethod
    def env_factory(self) -> EnvFactory:
        """The environment factory of the evaluation workers (picklable)."""

    def acted_object(self, task: str) -> str | None:
        """The object ``task`` acts on, keyed so in each episode's ``initial_state`` (None: not known).

        Its initial position (``initial_state[name][:2]``) is what a demo shows the policy where the
        instruction leaves it open (``dcvla analyze demo-features``' "where" probe).
        """
        return None

    def external_evaluation(
        self, run_dir: Path, executed_steps: int, episodes: int | None
    ) -> list[str] | None:
        """The commands that evaluate ``run_dir`` outside ``dcvla eval`` (None: ``dcvla eval`` runs it).

        For a benchmark whose simulator cannot run in dcvla's Python environment (RoboCasa-DC: ``dcvla
        serve`` plus its own client); by default ``dcvla eval`` runs the episodes through :meth:`env_factory`.
        """
        return None

    @abstractmethod
    def env_cameras(self, policy_cameras: Sequence[str], run_dir: Path) -> tuple[str, ...]:
        """The environment camera of each camera the policy was trained on, in the policy's order.

        Raises:
            InvalidInputError: A training camera the environment does not render.
        """

    def check_training_data(self, dataset_root: Path, policy_cameras: Sequence[str]) -> None:
        """Refuse a policy whose training images differ from what the environment renders (default: size).

        Raises:
            InvalidInputError: A training camera of another image size than :attr:`image_size`.
        """
        info = Path(dataset_root) / "meta" / "info.json"
        try:
            features = json.loads(info.read_text()).get("features", {})
        except (OSError, json.JSONDecodeError):
            return  # nothing to compare with (the dataset may live elsewhere than at training time)
        want = [self.image_size, self.image_size, 3]
        for camera in policy_cameras:
            shape = features.get(camera, {}).get("shape")
            if shape is not None and list(shape) != want:
                raise InvalidInputError(
                    f"{info}: the policy was trained on {camera} images of shape {shape}, but the benchmark "
                    f"{self.root} renders {want}"
                )

    @classmethod
    @abstractmethod
    def info(cls) -> dict[str, Any]:
        """The benchmark's metadata (tasks, splits, ...), JSON-ready (``dcvla benchmark info --json``)."""

    @classmethod
    @abstractmethod
    def print_info(cls, info: dict[str, Any]) -> None:
        """Print :meth:`info` for people (``dcvla benchmark info NAME``)."""

    @classmethod
    def expert_table(
        cls,
        tasks: Sequence[str] | None,
        seeds: int,
        first_seed: int,
        perturb: float,
        workers: int,
        progress: bool,
    ) -> dict[str, Any]:
        """Success of the benchmark's scripted experts per task and embodiment (``dcvla benchmark experts``).

        Optional: a benchmark without scripted experts keeps this default, which refuses.

        Raises:
            InvalidInputError: This benchmark has no scripted experts.
        """
        raise InvalidInputError(f"benchmark {cls.__name__} has no scripted experts to measure")

    @classmethod
    def print_expert_table(cls, table: dict[str, Any]) -> None:
        """Print :meth:`expert_table` for people."""
        raise InvalidInputError(f"benchmark {cls.__name__} has no scripted experts to measure")


def check_eval_split(split: str) -> None:
    """Refuse an ``eval.split`` other than ``seen``, ``unseen`` or ``all``.

    Raises:
        InvalidInputError: Any other value.
    """
    if split not in SPLITS:
        raise InvalidInputError(f"eval.split: expected seen, unseen or all, got {split!r}")


def read_json_object(path: Path, missing: str) -> dict[str, Any]:
    """A benchmark file that must hold a JSON object.

    Args:
        path: The file.
        missing: What to do when it is absent (appended to the error).

    Raises:
        InvalidInputError: Missing, unreadable, or not an object, naming the file.
    """
    if not path.is_file():
        raise InvalidInputError(f"{path}: missing; {missing}")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"{path}: unreadable ({exc})") from exc
    if not isinstance(data, dict):
        raise InvalidInputError(f"{path}: expected a JSON object")
    return data


def noise_seed(seed: int, task: str, eval_seed: int) -> int:
    """The policy-noise seed of one episode: a pure function of its env seed, task and ``eval.seed``."""
    sequence = np.random.SeedSequence([int(eval_seed), zlib.crc32(task.encode()), int(seed)])
    return int(sequence.generate_state(1, np.uint32)[0] & 0x7FFFFFFF)


def manifest_benchmark(root: str | Path) -> str | None:
    """The benchmark named by ``root/benchmark.json`` (its ``"benchmark"`` key, else the default), or None.

    None when ``root`` has no manifest (a dataset that no benchmark generated).
    """
    path = Path(root) / MANIFEST
    if not path.is_file():
        return None
    name = read_json_object(path, "no manifest").get("benchmark", DEFAULT_BENCHMARK)
    if not isinstance(name, str):
        raise InvalidInputError(f"{path}: expected a JSON object whose 'benchmark' is a name")
    return name


def benchmark_for(spec: BenchmarkConfig | None, dataset: str | Path) -> Benchmark:
    """The benchmark a run's training data belongs to (``data.benchmark`` and ``data.dataset``).

    Without ``data.benchmark`` (a run that names its dataset by path), the benchmark is the one whose
    manifest lies beside the dataset (``<dataset>/../benchmark.json``), with its default settings: a
    generated benchmark reads what it was generated with from its own files.

    Raises:
        InvalidInputError: No ``data.benchmark`` and no manifest beside the dataset, or an unknown name.
    """
    if spec is not None:
        return spec.build(spec.root_of(str(dataset)))
    root = Path(dataset).parent
    name = manifest_benchmark(root)
    if name is None:
        raise InvalidInputError(
            f"{root / MANIFEST}: missing; the run's data.dataset ({dataset}) belongs to no benchmark and it "
            "sets no data.benchmark, so there are no evaluation episodes (generate one, e.g. dcvla data "
            "generate tabletop, or name the benchmark in data.benchmark)"
        )
    config_class = BENCHMARKS.get(name)
    return config_class.model_validate({"type": name}).build(root)
