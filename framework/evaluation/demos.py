"""The demonstration of each evaluation episode, sampled and resized exactly as training sampled it.

What a method reads comes from its :class:`~framework.core.method.DataRequirements`:

* ``demo`` (:class:`~framework.core.method.DemoVideo`): ``num_frames`` frames uniformly over the demo episode,
  resized to ``image_size`` (the training loader's :func:`framework.data.samples.read_uniform_frames`);
* ``demo_pair`` only (:class:`~framework.core.method.DemoFramePair`: UniSkill): the whole demo at its native
  rate, resized like the training pairs, plus the expected robot episode length its progress mapping needs:
  ``L_demo`` times the median robot / demo length ratio of the training pairs of the same demo kind;
* neither: no demo (``no_demo``).

The camera is the request's or the demo dataset's first camera, as in training; ``demo_episode`` lets
:meth:`framework.inference.BatchedPolicy.start` reuse the training demo-feature cache.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from framework.core.errors import InvalidInputError, did_you_mean
from framework.core.method import DataRequirements
from framework.data.dataset import open_dataset
from framework.data.samples import read_uniform_frames, resize_frames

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
    """

    def __init__(self, requirements: DataRequirements, root: Path, training_pairs: tuple[Path, Path]) -> None:
        self.root = Path(root)
        self.video = requirements.demo
        self.pair = requirements.demo_pair if self.video is None else None
        request = self.video or self.pair
        self.camera: str | None = None
        self._dataset = None
        if request is not None:  # a method without a demo needs no demo dataset (until a video shows one)
            cameras = self.dataset.camera_keys
            self.camera = request.camera if request.camera is not None else next(iter(cameras), None)
            if self.camera not in cameras:
                raise InvalidInputError(
                    f"{self.root}: no demo camera {self.camera!r}{did_you_mean(str(self.camera), cameras)}; "
                    f"cameras: {', '.join(cameras)}"
                )
        self.length_ratio = _length_ratio(*map(Path, training_pairs)) if self.pair is not None else None

    def demo(self, episode: int) -> Demo:
        """The demo of evaluation-demo ``episode`` as the method consumes it."""
        if self.video is not None:
            frames = read_uniform_frames(
                self.dataset, self.camera, episode, self.video.num_frames, self.video.image_size
            )
            return Demo(frames, (self.root, episode, self.camera), None)
        if self.pair is not None:
            length = self.dataset.episode(episode).length
            frames = resize_frames(
                self.dataset.read_frames(self.camera, episode, np.arange(length)), self.pair.image_size
            )
            return Demo(frames, None, max(1, round(length * self.length_ratio)))
        return Demo(None, None, None)

    @property
    def dataset(self) -> Any:
        """The evaluation demo dataset (opened on first use)."""
        if self._dataset is None:
            if not (self.root / "meta" / "info.json").is_file():
                raise InvalidInputError(f"{self.root}: no evaluation demo dataset (meta/info.json missing)")
            self._dataset = open_dataset(self.root)
        return self._dataset

    def raw_frames(self, episode: int) -> np.ndarray:
        """The whole demo at its native size, ``(L, H, W, 3)`` uint8 (for rollout videos)."""
        camera = self.camera or next(iter(self.dataset.camera_keys))
        length = self.dataset.episode(episode).length
        return self.dataset.read_frames(camera, episode, np.arange(length))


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
