"""From an experiment's ``data:`` section to batches: dataset, normalizer, samples, DataLoader."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from framework.errors import InvalidInputError

if TYPE_CHECKING:
    from torch.utils.data import DataLoader, Sampler

    from framework.config.schema import ExperimentConfig
    from framework.data.lerobot_v3 import LeRobotV3Dataset
    from framework.data.normalize import Normalizer
    from framework.data.samples import TrainingSamples
    from framework.method import DataRequirements, Method

log = logging.getLogger(__name__)


def ensure_dataset(config: ExperimentConfig) -> None:
    """Write the synthetic dataset (and its paired demos) when ``data.synthetic`` is set and it is missing."""
    data = config.data
    root = Path(data.dataset)
    if (root / "meta" / "info.json").is_file() or data.synthetic is None:
        return
    from framework.data.synthetic import write_synthetic_dataset

    demo_root = Path(data.demo_dataset) if data.demo_dataset else None
    if demo_root is not None and (demo_root / "meta" / "info.json").is_file():
        raise InvalidInputError(
            f"{demo_root}: a demo dataset exists but its robot dataset {root} does not; "
            "remove the demo dataset to regenerate both, or point data.dataset at the right directory"
        )
    log.info("writing the synthetic dataset to %s%s", root, f" (demos: {demo_root})" if demo_root else "")
    try:
        write_synthetic_dataset(root, data.synthetic, demo_root=demo_root)
    except ValueError as exc:  # e.g. a frame size the video encoder cannot take
        raise InvalidInputError(f"data.synthetic: {exc}") from exc


@dataclass
class TrainingData:
    """The opened datasets of a run and what the policy needs to know about them.

    Attributes:
        config: The run's config.
        dataset: The robot dataset.
        demo_dataset: The paired demo dataset (None: demos come from ``dataset`` itself).
        cameras: Camera keys fed to the VLM, in order.
        normalizer: State/action normalizer (stored with every checkpoint).
        state_dim: Real state dimension.
        action_dim: Real action dimension.
        samples: Training samples; built by :meth:`attach_method` once the method's needs are known.
    """

    config: ExperimentConfig
    dataset: LeRobotV3Dataset
    demo_dataset: LeRobotV3Dataset | None
    cameras: list[str]
    normalizer: Normalizer
    state_dim: int
    action_dim: int
    samples: TrainingSamples | None = field(default=None)

    def attach_method(self, method: Method) -> TrainingSamples:
        """Build the samples with the method's extra features and demo video."""
        self.samples = make_samples(self, method.data_requirements())
        return self.samples

    def dataloader(self, batch_size: int, sampler: Sampler[int], seed: int) -> DataLoader:
        """Batches of :attr:`samples` in the order of ``sampler``."""
        from framework.data.loader import make_dataloader

        if self.samples is None:
            raise RuntimeError("call attach_method() before dataloader()")
        data = self.config.data
        return make_dataloader(
            self.samples,
            batch_size,
            sampler=sampler,
            num_workers=data.num_workers,
            prefetch_factor=data.prefetch_factor,
            seed=seed,
        )

    def describe(self) -> dict[str, Any]:
        """Facts stored in checkpoint metadata so that inference does not need the dataset."""
        data = self.config.data
        return {
            "dataset": str(self.dataset.root),
            "cameras": self.cameras,
            "state_key": data.state_key,
            "action_key": data.action_key,
            "state_dim": self.state_dim,
            "action_dim": self.action_dim,
            "embodiment_id": data.embodiment_id,
            "fps": self.dataset.fps,
        }


def _vector_dim(dataset: LeRobotV3Dataset, key: str, field_name: str) -> int:
    feature = dataset.features.get(key)
    if feature is None:
        from framework.errors import did_you_mean

        raise InvalidInputError(
            f"{dataset.root / 'meta' / 'info.json'}: no feature {key!r} (set by {field_name})"
            f"{did_you_mean(key, dataset.features)}; features: {', '.join(sorted(dataset.features))}"
        )
    shape = feature.get("shape", [])
    if len(shape) != 1:
        raise InvalidInputError(
            f"{dataset.root / 'meta' / 'info.json'}: feature {key!r} ({field_name}) must be a vector, "
            f"has shape {shape}"
        )
    return int(shape[0])


def build_training_data(config: ExperimentConfig) -> TrainingData:
    """Open the datasets of ``config.data`` (writing the synthetic one first if asked) and fit dimensions.

    Raises:
        InvalidInputError: A missing dataset, feature or camera; a state/action too wide for the backbone.
    """
    from framework.data.lerobot_v3 import LeRobotV3Dataset
    from framework.data.normalize import Normalizer

    data = config.data
    ensure_dataset(config)
    root = Path(data.dataset)
    if not (root / "meta" / "info.json").is_file():
        raise InvalidInputError(
            f"{root}: not a LeRobot v3.0 dataset (no meta/info.json); set data.dataset to a dataset root "
            "or add a data.synthetic section to generate one"
        )
    dataset = LeRobotV3Dataset(root)
    demo_dataset = LeRobotV3Dataset(Path(data.demo_dataset)) if data.demo_dataset else None
    cameras = list(data.cameras) if data.cameras is not None else sorted(dataset.camera_keys)
    missing = [c for c in cameras if c not in dataset.camera_keys]
    if missing or not cameras:
        raise InvalidInputError(
            f"{root}: data.cameras {missing or cameras} not in the dataset's cameras {dataset.camera_keys}"
        )
    state_dim = _vector_dim(dataset, data.state_key, "data.state_key")
    action_dim = _vector_dim(dataset, data.action_key, "data.action_key")
    backbone = config.backbone
    for dim, limit, what in (
        (state_dim, getattr(backbone, "max_state_dim", state_dim), "state"),
        (action_dim, getattr(backbone, "max_action_dim", action_dim), "action"),
    ):
        if dim > limit:
            raise InvalidInputError(
                f"{root}: {what} dimension {dim} exceeds backbone.max_{what}_dim ({limit})"
            )
    modes = {data.state_key: data.normalization, data.action_key: data.normalization}
    try:
        normalizer = Normalizer(dataset.stats, modes)
    except KeyError as exc:
        raise InvalidInputError(f"{root / 'meta' / 'stats.json'}: {exc.args[0]}") from exc
    return TrainingData(config, dataset, demo_dataset, cameras, normalizer, state_dim, action_dim)


def make_samples(data: TrainingData, requirements: DataRequirements) -> TrainingSamples:
    """Training samples of ``data`` carrying what ``requirements`` asks for."""
    from framework.data.samples import DemoRequest, ExtraKey, TrainingSamples

    cfg = data.config
    demo = None
    if requirements.demo is not None:
        demo = DemoRequest(
            num_frames=requirements.demo.num_frames,
            camera=requirements.demo.camera,
            image_size=requirements.demo.image_size,
            demo_dataset=data.demo_dataset,
        )
    extra = [ExtraKey(feature=x.feature, offsets=list(x.offsets), name=x.name) for x in requirements.extra]
    try:
        return TrainingSamples(
            data.dataset,
            data.cameras,
            cfg.data.state_key,
            cfg.data.action_key,
            action_horizon=getattr(cfg.backbone, "action_horizon", 16),
            normalizer=data.normalizer,
            embodiment_id=cfg.data.embodiment_id,
            episodes=cfg.data.episodes,
            extra=extra,
            demo=demo,
        )
    except (KeyError, ValueError) as exc:
        message = exc.args[0] if exc.args else str(exc)
        raise InvalidInputError(f"data: {message}") from exc
