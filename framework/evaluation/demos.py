"""The demonstration of each evaluation episode, sampled and resized exactly as training sampled it.

What a method reads comes from its :class:`~framework.core.method.DataRequirements`, through the one demo
processor training uses (:class:`framework.data.demos.DemoProcessor`): ``num_frames`` uniform frames of a
``demo`` video request, the whole demo for a ``demo_pair`` request (UniSkill; plus the expected robot
episode length its progress mapping needs: ``L_demo`` times the median robot / demo length ratio of the
training pairs of the same demo kind), nothing for neither (``no_demo``).

The camera is chosen as in training (:meth:`framework.data.demos.DemoProcessor.camera_of`): the
``data.demo_cameras`` camera of the evaluation episode's task or instruction (:func:`episode_names`), else
the request's, else the demo dataset's first; ``Demo.episode`` lets
:meth:`framework.inference.BatchedPolicy.start` reuse the training demo-feature cache.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from framework.core.benchmark import EvalEpisode
from framework.core.errors import InvalidInputError
from framework.core.method import DataRequirements
from framework.data.dataset import open_dataset
from framework.data.demos import DemoProcessor

log = logging.getLogger(__name__)


@dataclass
class Demo:
    """What :meth:`framework.inference.BatchedPolicy.start` takes for one episode's demo."""

    frames: torch.Tensor | None  # (T, 3, h, w) uint8 as the method trained on (None: no demo)
    episode: tuple[Path, int, str] | None  # (dataset root, episode, camera) for the feature cache
    episode_length: int | None  # expected robot episode length (progress-mapped demo pairs), else None


class DemoSource:
    """Demos of one evaluation demo dataset, prepared for one method.

    Args:
        requirements: The method's data requirements.
        root: The evaluation demo dataset (e.g. the tabletop's ``<benchmark>/eval/demos_gr1``).
        training_pairs: ``(robot dataset, demo dataset)`` of the training pairs of the same demo kind (they
            give the length ratio of demo pairs; :meth:`~framework.core.benchmark.Benchmark.training_pairs`).
        demo_cameras: The run's ``data.demo_cameras`` (``{task or instruction: camera}``; None: none).

    Raises:
        InvalidInputError: ``demo_cameras`` names a camera the evaluation demo dataset does not have.
    """

    def __init__(
        self,
        requirements: DataRequirements,
        root: Path,
        training_pairs: tuple[Path, Path],
        demo_cameras: Mapping[str, str] | None = None,
    ) -> None:
        self.root = Path(root)
        self.processor = DemoProcessor.for_method(requirements, demo_cameras)
        self.camera: str | None = None  # the default camera (of an episode no demo_cameras key names)
        self._dataset = None
        if self.processor.needs_demo:  # a method without a demo opens no demo dataset (until a video does)
            self.camera = self.processor.camera_of(self.dataset)
        pairs = self.processor.mode == "all"  # progress-mapped demo pairs need the expected robot length
        self.length_ratio = _length_ratio(*map(Path, training_pairs)) if pairs else None

    def camera_for(self, names: Sequence[str] = ()) -> str:
        """The demo camera of an evaluation episode named ``names`` (:func:`episode_names`)."""
        return self.processor.camera_of(self.dataset, names=names)

    def demo(self, episode: int, names: Sequence[str] = ()) -> Demo:
        """The demo of evaluation-demo ``episode`` as the method consumes it.

        Args:
            episode: The episode of the evaluation demo dataset.
            names: The evaluation episode's task and instruction (:func:`episode_names`), which pick its
                ``data.demo_cameras`` camera.
        """
        if not self.processor.needs_demo:
            return Demo(None, None, None)
        camera = self.camera_for(names)
        frames = self.processor.from_dataset(self.dataset, episode, camera)
        if self.processor.mode == "uniform":
            return Demo(frames, (self.root, episode, camera), None)
        assert self.length_ratio is not None
        return Demo(frames, None, max(1, round(len(frames) * self.length_ratio)))

    @property
    def dataset(self) -> Any:
        """The evaluation demo dataset (opened on first use)."""
        if self._dataset is None:
            if not (self.root / "meta" / "info.json").is_file():
                raise InvalidInputError(f"{self.root}: no evaluation demo dataset (meta/info.json missing)")
            self._dataset = open_dataset(self.root)
        return self._dataset

    def raw_frames(self, episode: int, names: Sequence[str] = ()) -> np.ndarray:
        """The whole demo at its native size, ``(L, H, W, 3)`` uint8 (for rollout videos)."""
        camera = self.camera_for(names) if self.processor.needs_demo else next(iter(self.dataset.camera_keys))
        length = self.dataset.episode(episode).length
        return self.dataset.read_frames(camera, episode, np.arange(length))


def episode_names(episode: EvalEpisode) -> tuple[str, ...]:
    """``(task, instruction)`` of an evaluation episode: the names ``data.demo_cameras`` may map.

    After :func:`swap_demos` the camera still follows the evaluated episode's task.
    """
    return tuple(name for name in (episode.task, episode.instruction) if name)


def _length_ratio(robot_root: Path, demo_root: Path) -> float:
    """Median robot / demo episode length over the training pairs in ``demo_root`` (1.0 when unknown)."""
    try:
        pairs = json.loads((demo_root / "meta" / "pairing.json").read_text())["pairs"]
        robot, demo = open_dataset(robot_root), open_dataset(demo_root)
        ratios = [robot.episode(r).length / demo.episode(d).length for d, r in pairs]
    except (OSError, KeyError, ValueError, TypeError, IndexError) as exc:
        log.warning(
            "%s: no training pairs to scale demo lengths (%s); expected length = demo length", demo_root, exc
        )
        return 1.0
    return float(np.median(ratios)) if ratios else 1.0


def swap_demos(episodes: list[EvalEpisode], seed: int = 0) -> list[EvalEpisode]:
    """The episodes, each conditioned on another episode's demo (the closed-loop demo-use probe).

    The other episode has the same instruction and another task where there is one (a demo-needed
    family's other target: the demo now shows the wrong object), else the same task and another seed
    (the right task from another initial state). An episode alone in its task keeps its demo.

    Args:
        episodes: The evaluation episodes.
        seed: Seed of the choice among the candidates.

    Returns:
        The episodes in the same order with ``demo_episode`` replaced.
    """
    rng = np.random.default_rng(seed)
    swapped = []
    for episode in episodes:
        family = [o for o in episodes if o.instruction == episode.instruction and o.task != episode.task]
        same_task = [o for o in episodes if o.task == episode.task and o.seed_index != episode.seed_index]
        pool = family or same_task
        if not pool:
            swapped.append(episode)
            continue
        other = pool[int(rng.integers(len(pool)))]
        swapped.append(replace(episode, demo_episode=other.demo_episode))
    return swapped
