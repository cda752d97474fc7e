"""The evaluation side of a generated tabletop benchmark: its seeds, their demos, the episodes to run.

A benchmark root (``Path(config.data.dataset).parent`` of a run) holds ``benchmark.json`` (the generation
settings: image size, fps) and ``eval/seeds.json`` (per evaluation seed: task, instruction, seed, initial
object state, the episode index of its paired demo in ``eval/demos_gr1`` and ``eval/demos_panda``); see
:mod:`framework.benchmarks.tabletop.generate`. Nothing here imports robosuite or torch.
"""

from __future__ import annotations

import json
import logging
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from framework.core.errors import InvalidInputError, did_you_mean

log = logging.getLogger(__name__)

SEEDS_FILE = "eval/seeds.json"  # framework.benchmarks.tabletop.generate.SEEDS_FILE (kept import-free)
MANIFEST = "benchmark.json"
DEMO_SETS = {"cross": ("eval/demos_gr1", "gr1"), "same": ("eval/demos_panda", "panda")}  # dir, seeds key
ENV_CAMERAS = ("front", "side", "wrist")  # the tabletop env's camera names


@dataclass(frozen=True)
class EvalEpisode:
    """One evaluation episode: a seed of the benchmark and what conditions the policy on it."""

    task: str  # task name
    seed: int  # the environment's reset seed
    seed_index: int  # index of the seed among its task's evaluation seeds
    instruction: str  # language instruction
    initial_state: dict[str, Any]  # object state the episode starts from (``TabletopEnv.set_object_state``)
    demo_episode: int  # episode of the paired demo in the demo dataset
    max_steps: int  # step limit
    noise_seed: int  # seed of the policy's sampling noise for this episode
    record_video: bool  # write a rollout video of it
    split: str = "unseen"  # "seen": a held-out state of a task the benchmark trains on; "unseen": a new task

    @property
    def key(self) -> tuple[str, int]:
        """``(task, seed_index)``: what identifies the episode in the records."""
        return self.task, self.seed_index


@dataclass(frozen=True)
class Benchmark:
    """A generated tabletop benchmark's evaluation inputs."""

    root: Path  # the benchmark directory
    image_size: int  # side of every camera image it was generated with
    fps: int  # control frequency = frames per second of its datasets
    seeds: list[dict[str, Any]]  # eval/seeds.json "seeds", each with its "split" ("seen" | "unseen")
    generation: dict[str, Any] = field(default_factory=dict)  # benchmark.json "generation" (the settings)

    def demo_root(self, demos: str) -> Path:
        """The evaluation demo dataset of ``demos`` (``"cross"``: the GR1's, ``"same"``: the Panda's)."""
        return self.root / DEMO_SETS[demos][0]

    @property
    def tasks(self) -> list[str]:
        """Tasks with evaluation seeds, in the order of ``seeds.json``."""
        return list(dict.fromkeys(s["task"] for s in self.seeds))

    @property
    def trained_tasks(self) -> list[str]:
        """Tasks with training episodes: the split's seen tasks among the generated ones, or all of them."""
        from framework.benchmarks.tabletop.splits import trained_tasks

        return list(trained_tasks(self.generation.get("split"), list(self.generation.get("tasks") or [])))

    def split_of(self, task: str) -> str:
        """``"seen"`` for a task the benchmark trains on, else ``"unseen"``."""
        return "seen" if task in self.trained_tasks else "unseen"

    def generate_command(self) -> str:
        """The ``dcvla data generate tabletop`` command of this benchmark's settings (rerun: completes it)."""
        g = self.generation
        parts = ["dcvla data generate tabletop"]
        if g.get("split") is not None:
            parts.append(f"--split {g['split']}")
        from framework.benchmarks.tabletop.generate import DEFAULT_SETTINGS
        from framework.benchmarks.tabletop.splits import generation_tasks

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


def _read_json(path: Path, what: str) -> dict[str, Any]:
    if not path.is_file():
        raise InvalidInputError(f"{path}: missing; {what}")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"{path}: unreadable ({exc})") from exc
    if not isinstance(data, dict):
        raise InvalidInputError(f"{path}: expected a JSON object")
    return data


def load_benchmark(root: Path) -> Benchmark:
    """Read the benchmark at ``root`` (``benchmark.json`` and ``eval/seeds.json``).

    Raises:
        InvalidInputError: A missing or malformed file, naming the file and key.
    """
    root = Path(root)
    hint = "dcvla eval needs a run trained on a generated tabletop benchmark (dcvla data generate tabletop)"
    manifest = _read_json(root / MANIFEST, hint)
    generation = manifest.get("generation")
    if not isinstance(generation, dict) or not isinstance(generation.get("image_size"), int):
        raise InvalidInputError(f"{root / MANIFEST}: expected generation.image_size (int)")
    seeds = _read_json(root / SEEDS_FILE, hint).get("seeds")
    if not isinstance(seeds, list):
        raise InvalidInputError(f"{root / SEEDS_FILE}: expected a 'seeds' list")
    required = {
        "task": str,
        "instruction": str,
        "index": int,
        "seed": int,
        "demos": dict,
        "initial_state": dict,
    }
    for i, entry in enumerate(seeds):
        bad = [
            k for k, t in required.items() if not isinstance(entry, dict) or not isinstance(entry.get(k), t)
        ]
        if bad:
            raise InvalidInputError(
                f"{root / SEEDS_FILE}: seeds[{i}] lacks or mistypes {bad} (expected "
                + ", ".join(f"{k}: {t.__name__}" for k, t in required.items())
                + ")"
            )
    bench = Benchmark(root, int(generation["image_size"]), int(generation.get("fps", 20)), seeds, generation)
    for entry in seeds:  # seeds.json written before seen tasks had seeds has no split: from the settings
        entry.setdefault("split", bench.split_of(entry["task"]))
    return bench


def noise_seed(seed: int, task: str, eval_seed: int) -> int:
    """The policy-noise seed of one episode: a pure function of its env seed, task and ``eval.seed``."""
    sequence = np.random.SeedSequence([int(eval_seed), zlib.crc32(task.encode()), int(seed)])
    return int(sequence.generate_state(1, np.uint32)[0] & 0x7FFFFFFF)


def select_episodes(
    bench: Benchmark,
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
        bench: The benchmark.
        demos: ``"cross"`` or ``"same"``: which paired demo conditions each episode.
        tasks: Evaluation tasks (None: every task with evaluation seeds).
        episodes: The first N seeds per task (None: all).
        max_steps: Step limit of every episode (None: each task's ``TaskSpec.max_steps``).
        eval_seed: ``eval.seed`` (folded into each episode's noise seed).
        videos_per_task: The first this many episodes of each task get a rollout video.
        split: ``"seen"`` (held-out seeds of the training tasks), ``"unseen"`` (tasks never trained on) or
            ``"all"``.

    Raises:
        InvalidInputError: A task without evaluation seeds, or a split without any (a benchmark generated
            before seen tasks had seeds: the message gives the command that adds them).
    """
    from framework.benchmarks.tabletop.tasks import get_task

    if split not in ("seen", "unseen", "all"):
        raise InvalidInputError(f"eval.split: expected seen, unseen or all, got {split!r}")
    available = [t for t in bench.tasks if split == "all" or bench.split_of(t) == split]
    lacking = [t for t in bench.trained_tasks if t not in bench.tasks]
    if lacking and split in ("seen", "all"):
        hint = (
            f"{bench.root / SEEDS_FILE}: no evaluation seeds for the seen (training) task(s) "
            f"{', '.join(lacking)}: the benchmark was generated before seen tasks got held-out seeds. Add "
            "them (the training episodes are kept, the existing seeds stay the same): "
            + bench.generate_command()
        )
        if split == "seen" and not available:
            raise InvalidInputError(hint)
        log.warning("%s", hint)
    if not available and tasks is None:
        raise InvalidInputError(f"{bench.root / SEEDS_FILE}: no evaluation seeds of split {split!r}")
    chosen = list(available if tasks is None else tasks)
    for task in chosen:
        if task not in available:
            where = "" if split == "all" else f" of split {split!r}"
            raise InvalidInputError(
                f"eval.tasks: {task!r} has no evaluation seeds{where} in {bench.root / SEEDS_FILE}"
                f"{did_you_mean(task, available)}; tasks with seeds: {', '.join(available) or '(none)'}"
            )
    key = DEMO_SETS[demos][1]
    out = []
    for task in chosen:
        entries = sorted((s for s in bench.seeds if s["task"] == task), key=lambda s: s["index"])
        if episodes is not None and episodes > len(entries):
            log.warning("%s: %d evaluation seeds asked, the benchmark has %d", task, episodes, len(entries))
        for entry in entries[:episodes]:
            if not isinstance(entry["demos"].get(key), int):
                raise InvalidInputError(f"{bench.root / SEEDS_FILE}: seed {entry['seed']} lacks demos.{key}")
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


def env_cameras(policy_cameras: Sequence[str], run_dir: Path) -> tuple[str, ...]:
    """The tabletop env camera of each camera the policy was trained on, in the policy's order.

    ``observation.images.front`` -> ``front``.

    Raises:
        InvalidInputError: A training camera the env does not have.
    """
    names = tuple(str(c).rsplit(".", 1)[-1] for c in policy_cameras)
    unknown = [c for c, n in zip(policy_cameras, names, strict=True) if n not in ENV_CAMERAS]
    if unknown or not names:
        raise InvalidInputError(
            f"{run_dir}: the policy was trained on cameras {list(policy_cameras)}; the tabletop env renders "
            f"{', '.join(ENV_CAMERAS)} (as observation.images.<name>), so {unknown or 'none'} cannot be fed"
        )
    return names


def check_image_size(bench: Benchmark, dataset_root: Path, policy_cameras: Sequence[str]) -> None:
    """Check that the training images have the size the benchmark's env renders (``benchmark.json``).

    Raises:
        InvalidInputError: A training camera of another size.
    """
    info = Path(dataset_root) / "meta" / "info.json"
    try:
        features = json.loads(info.read_text()).get("features", {})
    except (OSError, json.JSONDecodeError):
        log.warning("%s: unreadable; the training image size is not checked", info)
        return
    want = [bench.image_size, bench.image_size, 3]
    for camera in policy_cameras:
        shape = features.get(camera, {}).get("shape")
        if shape is not None and list(shape) != want:
            raise InvalidInputError(
                f"{info}: the policy was trained on {camera} images of shape {shape}, but the benchmark "
                f"{bench.root} renders {want} ({MANIFEST}: generation.image_size)"
            )
