"""The training-data builder: from an experiment's ``data:`` section to batches.

It opens the datasets (generating the benchmark's or the synthetic one first when asked), fits the
dimensions and the normalizer, and, once the method is known, builds its samples
(:func:`framework.data.method_samples.method_samples`) and the DataLoader.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch.utils.data import Dataset

from framework.core.benchmark import benchmark_for
from framework.core.errors import InvalidInputError
from framework.data.demo_cameras import check_demo_cameras
from framework.data.meta import camera_image_size

if TYPE_CHECKING:
    from torch.utils.data import DataLoader, Sampler

    from framework.config.schema import ExperimentConfig
    from framework.core.method import DataRequirements, Method
    from framework.data.dataset import Dataset
    from framework.data.method_samples import SampleSource
    from framework.data.normalize import Normalizer

log = logging.getLogger(__name__)


def ensure_dataset(config: ExperimentConfig) -> None:
    """Generate the dataset when it is missing and ``data.benchmark`` or ``data.synthetic`` says how.

    Raises:
        InvalidInputError: With ``data.benchmark``, a ``data.dataset`` that is not the benchmark's training
            set; a benchmark whose data cannot be made here (the message says how to get it).
    """
    data = config.data
    root = Path(data.dataset)
    if (root / "meta" / "info.json").is_file():
        return
    if data.benchmark is not None:
        spec = data.benchmark
        expected = spec.training_datasets(spec.root_of(data.dataset))[0]
        if Path(expected) != root:
            raise InvalidInputError(
                f"data.dataset: with data.benchmark ({spec.type}) it must be the benchmark's training set, "
                f"<benchmark dir>/{Path(expected).name}; got {data.dataset!r}"
            )
        benchmark_for(spec, data.dataset).ensure_data()
        return
    if data.synthetic is None:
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
    dataset: Dataset
    demo_dataset: Dataset | None
    cameras: list[str]
    normalizer: Normalizer
    state_dim: int
    action_dim: int
    samples: Dataset | None = field(default=None)

    def attach_method(self, method: Method, device: torch.device | str = "cpu") -> Dataset:
        """Build the samples with the method's extra features and demo video (or cached demo features).

        Args:
            method: The run's method (its :meth:`~framework.core.method.Method.data_requirements`).
            device: Where a cacheable demo encoder runs while demos are encoded once.
        """
        self.samples = self.samples_for(method.data_requirements(), method, device)
        return self.samples

    def samples_for(
        self, requirements: DataRequirements, method: Method | None = None, device: torch.device | str = "cpu"
    ) -> Dataset:
        """Samples carrying what ``requirements`` asks for (built by ``data.method_samples``).

        The normalizer becomes the samples' (extended with the extras the method normalizes).
        """
        from framework.data.method_samples import method_samples

        samples, self.normalizer = method_samples(self.sample_source(), requirements, method, device)
        return samples

    def sample_source(self) -> SampleSource:
        """The opened datasets and this run's data settings, as the sample builder takes them."""
        from framework.data.demo_cache import default_cache_dir
        from framework.data.method_samples import SampleSource

        data = self.config.data
        return SampleSource(
            dataset=self.dataset,
            demo_dataset=self.demo_dataset,
            cameras=self.cameras,
            state_key=data.state_key,
            action_key=data.action_key,
            action_horizon=int(getattr(self.config.backbone, "action_horizon", 16)),
            normalizer=self.normalizer,
            normalization=data.normalization,
            embodiment_id=data.embodiment_id,
            episodes=data.episodes,
            demo_cameras=dict(data.demo_cameras),
            cache_demo_features=data.cache_demo_features,
            cache_dir=Path(data.demo_cache_dir) if data.demo_cache_dir else default_cache_dir(),
        )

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
            "camera_size": self._camera_size(),
            # the per-task demo camera and the demo dataset's first camera (the server's default view)
            "demo_cameras": dict(data.demo_cameras),
            "demo_dataset_camera": next(iter((self.demo_dataset or self.dataset).camera_keys), None),
        }

    def _camera_size(self) -> list[int] | None:
        """``[H, W]`` of the first training camera as ``info.json`` states it (None: not stated)."""
        size = camera_image_size(self.dataset.features.get(self.cameras[0], {})) if self.cameras else None
        return None if size is None else list(size)


def _vector_dim(dataset: Dataset, key: str, field_name: str) -> int:
    feature = dataset.features.get(key)
    if feature is None:
        from framework.core.errors import did_you_mean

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


def open_datasets(data: Any) -> tuple[Dataset, Dataset | None]:
    """The robot dataset of a ``data:`` section and its paired demo dataset.

    Returns:
        ``(dataset, demo_dataset)``; ``demo_dataset`` is None when there is none or it is the robot
        dataset itself (each episode is then its own demo).
    """
    from framework.data.dataset import open_dataset

    dataset = open_dataset(Path(data.dataset))
    own = not data.demo_dataset or Path(data.demo_dataset).resolve() == Path(data.dataset).resolve()
    return dataset, None if own else open_dataset(Path(data.demo_dataset))


def build_training_data(config: ExperimentConfig) -> TrainingData:
    """Open the datasets of ``config.data`` (writing the synthetic one first if asked) and fit dimensions.

    Raises:
        InvalidInputError: A missing dataset, feature or camera; a state/action too wide for the backbone.
    """
    from framework.data.normalize import Normalizer

    data = config.data
    ensure_dataset(config)
    root = Path(data.dataset)
    if not (root / "meta" / "info.json").is_file():
        raise InvalidInputError(
            f"{root}: not a LeRobot v3.0 dataset or GR00T v2 dataset (no meta/info.json); "
            "set data.dataset to a dataset root "
            "or add a data.synthetic section to generate one"
        )
    dataset, demo_dataset = open_datasets(data)
    demos = demo_dataset or dataset
    check_demo_cameras(data.demo_cameras, demos.root, list(demos.camera_keys))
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
