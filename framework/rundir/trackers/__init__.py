"""Experiment trackers: where a run's scalars, hyperparameters and rollout videos are logged.

``train.loggers`` names them (:class:`~framework.config.schema.TrainConfig`); :func:`build_trackers` makes
them for one process of a run; :class:`Trackers` hands every call to each. One module per tracker:

* ``jsonl`` (:mod:`.jsonl`): one JSON line per logged step in ``metrics.jsonl``, the source of truth that
  ``dcvla`` itself reads (plots, learning curves, resume trimming). Always on.
* ``tensorboard`` (:mod:`.tensorboard_tracker`): event files in ``RUN_DIR/tensorboard``.
* ``wandb`` (:mod:`.wandb_tracker`): a Weights & Biases run in ``RUN_DIR/wandb`` (offline unless an API
  key is set; ``wandb sync`` uploads it later).

The optional packages are imported only when their tracker is selected. Only the main process of a
multi-process run makes trackers (the others pass ``names=()``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from framework.core.errors import InvalidInputError

if TYPE_CHECKING:
    import numpy as np

TRACKERS = ("jsonl", "tensorboard", "wandb")  # the names train.loggers accepts
TENSORBOARD_DIR = "tensorboard"  # RUN_DIR/tensorboard: the TensorBoard event files
WANDB_DIR = "wandb"  # RUN_DIR/wandb: W&B's run folders (offline-run-* / run-*)


class Tracker(Protocol):
    """What every tracker does; a tracker skips what it has no place for (e.g. jsonl: videos)."""

    def log_scalars(self, step: int, scalars: Mapping[str, float | None]) -> None:
        """Log ``scalars`` (name: value; None: not measured this time, skipped) at ``step``."""

    def log_hparams(self, config: Mapping[str, Any]) -> None:
        """Record the resolved config (nested dicts and lists, as ``config.yaml`` holds it)."""

    def log_video(self, tag: str, video: Path | np.ndarray, step: int, fps: int) -> None:
        """Log one video: an mp4 file or uint8 frames ``(T, H, W, 3)``, played at ``fps``."""

    def close(self) -> None:
        """Flush and release the tracker's files (and, for W&B, finish the run)."""


class Trackers:
    """Several trackers as one: each call goes to every tracker, in order.

    Args:
        trackers: The trackers (none: every call does nothing, e.g. on a non-main process).
    """

    def __init__(self, trackers: Sequence[Tracker] = ()) -> None:
        self.trackers = list(trackers)

    def log_scalars(self, step: int, scalars: Mapping[str, float | None]) -> None:
        """:meth:`Tracker.log_scalars` on each tracker."""
        for tracker in self.trackers:
            tracker.log_scalars(step, scalars)

    def log_hparams(self, config: Mapping[str, Any]) -> None:
        """:meth:`Tracker.log_hparams` on each tracker."""
        for tracker in self.trackers:
            tracker.log_hparams(config)

    def log_video(self, tag: str, video: Path | np.ndarray, step: int, fps: int) -> None:
        """:meth:`Tracker.log_video` on each tracker."""
        for tracker in self.trackers:
            tracker.log_video(tag, video, step, fps)

    def close(self) -> None:
        """Close every tracker, even when one of them fails (the first error is raised after)."""
        errors: list[BaseException] = []
        for tracker in self.trackers:
            try:
                tracker.close()
            except Exception as exc:  # the others still flush their files
                errors.append(exc)
        self.trackers = []
        if errors:
            raise errors[0]

    def __enter__(self) -> Trackers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_names(names: Iterable[str], source: str = "train.loggers") -> list[str]:
    """``names`` checked against :data:`TRACKERS`, without repeats, with jsonl first (added if missing).

    Raises:
        InvalidInputError: An unknown or repeated name (the message names ``source``).
    """
    names = list(names)
    unknown = [name for name in names if name not in TRACKERS]
    if unknown:
        raise InvalidInputError(f"{source}: unknown logger {unknown[0]!r}; expected some of {list(TRACKERS)}")
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise InvalidInputError(f"{source}: {', '.join(repeated)} listed more than once (got {names})")
    return ["jsonl", *(name for name in names if name != "jsonl")]


def build_trackers(
    names: Iterable[str],
    run_dir: Path,
    run_name: str,
    job_type: str,
    metrics_file: Path | None,
    start_step: int = 0,
) -> Trackers:
    """The trackers ``names`` of one run directory.

    Args:
        names: Tracker names (:data:`TRACKERS`); jsonl is added when missing unless ``metrics_file`` is
            None.
        run_dir: The run directory (TensorBoard and W&B files go under it).
        run_name: The run's name (the W&B run's display name and group).
        job_type: What the process does: ``train``, ``eval`` or ``pretrain`` (W&B's job type).
        metrics_file: The jsonl tracker's file (appended to; None: no jsonl tracker, e.g. for
            ``dcvla eval``, whose records and summary are its own files).
        start_step: The step a resumed run continues from (TensorBoard discards its earlier events after
            it; W&B continues the same run).

    Raises:
        InvalidInputError: An unknown name; tensorboard or wandb selected but not installed (the message
            names the ``track`` extra).
    """
    names = check_names(names)
    trackers: list[Tracker] = []
    for name in names:
        if name == "jsonl":
            if metrics_file is None:
                continue
            from framework.rundir.trackers.jsonl import JsonlTracker

            trackers.append(JsonlTracker(metrics_file))
        elif name == "tensorboard":
            from framework.rundir.trackers.tensorboard_tracker import TensorBoardTracker

            trackers.append(TensorBoardTracker(Path(run_dir) / TENSORBOARD_DIR, purge_step=start_step))
        else:
            from framework.rundir.trackers.wandb_tracker import WandbTracker

            trackers.append(WandbTracker(Path(run_dir), run_name, job_type, resume=start_step > 0))
    return Trackers(trackers)


def flatten_config(config: Mapping[str, Any], prefix: str = "") -> dict[str, bool | int | float | str]:
    """Nested ``config`` as ``{"train.lr": 1e-4, ...}`` (lists and None as their JSON text)."""
    import json

    flat: dict[str, bool | int | float | str] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten_config(value, f"{name}."))
        elif isinstance(value, bool | int | float | str):
            flat[name] = value
        else:
            flat[name] = json.dumps(value)
    return flat
