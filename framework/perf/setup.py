"""Bench subjects: a synthetic dataset, and each method's policy and batch built by the real pipeline.

Policies are built the way training builds them (:func:`framework.config.loader.resolve`,
:func:`framework.training.data.build_training_data`, :func:`framework.policy.build_policy`), and batches
come through the training samples, so cached demo features (``data.cache_demo_features``) are in the batch
exactly as the training loop sees them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch

from framework.core.registry import METHODS

# Method fields at the `small` backbone size: the CPU-size settings of experiments/tabletop/demo_needed.yaml
# (those of the quickstart until it moved to the `tiny` backbone).
SMALL_METHODS: dict[str, dict[str, Any]] = {
    "vid2robot": {"num_frames": 16, "embed_dim": 128},
    "uniskill": {"isd_size": "tiny", "skill_interval": 20},
    "vivla": {
        "encoder_size": "small",
        "num_frames": 16,
        "perceiver_heads": 4,
        "perceiver_head_dim": 32,
        "laq_size": "tiny",
        "lact_camera": "observation.images.front",
    },
    "seetraceact": {"encoder_size": "small", "num_frames": 16},
}
BASELINE = "no_demo"  # the method every other is compared with
T = TypeVar("T", bound="FromSizes")


def baseline_first(
    methods: tuple[str, ...] | list[str] | None, default: tuple[str, ...] | None = None
) -> list[str]:
    """The methods to bench (``methods``, else ``default``, else every registered one), ``BASELINE`` first.

    The baseline goes first so that every ratio to it has its denominator when the method is timed.
    """
    names = list(methods or default or METHODS.names())
    if BASELINE in names:
        names.remove(BASELINE)
        names.insert(0, BASELINE)
    return names


class FromSizes:
    """Mixin of the bench configs: built from command-line sizes, over ``QUICK_SIZES`` with ``--quick``."""

    QUICK_SIZES: ClassVar[dict[str, Any]] = {}  # the --quick sizes (each config sets its own)

    @classmethod
    def from_sizes(cls: type[T], quick: bool, **sizes: Any) -> T:
        """From command-line sizes (None: the field's default), over ``QUICK_SIZES`` with ``--quick``.

        Args:
            quick: Whether ``--quick`` was given (then ``QUICK_SIZES`` and ``quick=True`` apply first).
            **sizes: Sizes from the command line; None leaves the field at its (quick) default.
        """
        given = {k: v for k, v in sizes.items() if v is not None}
        return cls(**({**cls.QUICK_SIZES, "quick": True, **given} if quick else given))


@dataclass(frozen=True)
class DataSize:
    """The synthetic dataset a bench runs on (written once into the work directory)."""

    num_tasks: int
    episodes_per_task: int
    min_length: int
    max_length: int
    image_size: int
    use_videos: bool


QUICK_DATA = DataSize(2, 2, 16, 20, 32, False)  # PNG frames: written and read in a few seconds
FULL_DATA = DataSize(2, 3, 40, 60, 64, True)  # mp4 frames, decoded by the loader as in real training


def method_section(name: str, size: str, **fields: Any) -> dict[str, Any]:
    """The ``method:`` section of ``name`` at backbone ``size`` (tiny: the method's ``tiny_overrides``).

    Args:
        name: Registered method name.
        size: Backbone size preset (``tiny``, ``small``, ``n1.5``); ``n1.5`` uses the method's defaults.
        **fields: Further method fields (override the preset's).
    """
    preset: dict[str, Any] = {}
    if size == "tiny":
        preset = dict(METHODS.get(name).tiny_overrides)
    elif size == "small":
        preset = dict(SMALL_METHODS.get(name, {}))
    return {"type": name, **preset, **fields}


def experiment(
    work_dir: Path,
    method: dict[str, Any],
    backbone: dict[str, Any],
    data: DataSize,
    batch_size: int,
    **data_fields: Any,
) -> dict[str, Any]:
    """A raw experiment dict on the bench's synthetic dataset (written on first use).

    Args:
        work_dir: Holds the datasets (``robot``, ``demo``) and the demo-feature cache.
        method: The ``method:`` section.
        backbone: The ``backbone:`` section.
        data: Synthetic dataset size.
        batch_size: ``train.batch_size``.
        **data_fields: Further ``data:`` fields (e.g. ``num_workers``).
    """
    tag = f"{data.num_tasks}x{data.episodes_per_task}_{data.image_size}{'v' if data.use_videos else 'p'}"
    root = work_dir / f"data_{tag}"
    synthetic = {
        "num_tasks": data.num_tasks,
        "episodes_per_task": data.episodes_per_task,
        "min_length": data.min_length,
        "max_length": data.max_length,
        "image_size": data.image_size,
        "use_videos": data.use_videos,
    }
    return {
        "name": f"bench_{method['type']}",
        "backbone": {"type": "gr00t_n15", **backbone},
        "method": method,
        "data": {
            "dataset": str(root / "robot"),
            "demo_dataset": str(root / "demo"),
            "synthetic": synthetic,
            "cache_demo_features": True,
            "demo_cache_dir": str(work_dir / "demo_cache"),
            **data_fields,
        },
        "train": {"steps": 1, "batch_size": batch_size, "warmup_steps": 0},
    }


@dataclass
class Subject:
    """One method ready to bench.

    Attributes:
        name: The method name.
        config: The resolved experiment config.
        policy: The policy (on ``device``).
        batch: A collated training batch on ``device`` (``demo_features`` when the method caches them).
        data: The opened training data (samples attached).
    """

    name: str
    config: Any
    policy: Any
    batch: dict[str, Any]
    data: Any


def to_device(batch: dict[str, Any], device: torch.device | str) -> dict[str, Any]:
    """``batch`` with every tensor moved to ``device``."""
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def build_subject(raw: dict[str, Any], batch_size: int, device: torch.device | str, seed: int = 0) -> Subject:
    """Build the policy and one collated batch of ``batch_size`` samples spread over the dataset.

    Args:
        raw: A raw experiment dict (:func:`experiment`).
        batch_size: Samples in the batch.
        device: Where the policy, the batch and the demo encoder (for the cache) go.
        seed: Initialization seed.
    """
    from framework.config.loader import resolve
    from framework.data.loader import collate
    from framework.policy import build_policy
    from framework.training.data import build_training_data

    config = resolve(raw, source=f"<bench {raw['method']['type']}>")
    torch.manual_seed(seed)
    data = build_training_data(config)
    policy = build_policy(config, action_dim=data.action_dim).to(device)
    samples = data.attach_method(policy.method, device)
    picks = np.linspace(0, len(samples) - 1, batch_size).round().astype(int)
    batch = to_device(collate([samples[int(i)] for i in picks]), device)
    return Subject(raw["method"]["type"], config, policy, batch, data)


def demo_input(subject: Subject, episode: int = 0) -> tuple[torch.Tensor | None, int | None]:
    """The demo of robot ``episode``'s paired demonstration as :meth:`BatchedPolicy.start` takes it.

    Sampled by the demo processor training and evaluation use (:class:`framework.data.demos.DemoProcessor`,
    camera included: ``data.demo_cameras`` of the robot episode's task):
    ``num_frames`` uniform frames for a ``demo`` request, the whole demo for a ``demo_pair`` request (with
    the robot episode's length as the expected length), nothing for neither.

    Returns:
        ``(frames (T, 3, h, w) uint8 or None, expected episode length or None)``.
    """
    from framework.data.demo_cameras import episode_names
    from framework.data.demos import DemoProcessor
    from framework.data.samples import pair_episodes

    demo_cameras = subject.data.config.data.demo_cameras
    processor = DemoProcessor.for_method(subject.policy.method.data_requirements(), demo_cameras)
    if not processor.needs_demo:
        return None, None
    robot = subject.data.dataset
    dataset, demo_episode = pair_episodes(robot, subject.data.demo_dataset, [episode])[episode]
    camera = processor.camera_of(dataset, names=episode_names(robot, episode))
    frames = processor.from_dataset(dataset, demo_episode, camera)
    return frames, None if processor.mode == "uniform" else robot.episode(episode).length
