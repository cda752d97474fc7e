"""From an experiment's ``data:`` section to batches: dataset, normalizer, samples, DataLoader."""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch.utils.data import Dataset

from framework.core.benchmark import benchmark_for
from framework.core.errors import InvalidInputError
from framework.data.meta import camera_image_size

if TYPE_CHECKING:
    from torch.utils.data import DataLoader, Sampler

    from framework.config.schema import ExperimentConfig
    from framework.core.method import DataRequirements, DemoVideo, FramePairLabels, Method
    from framework.data.dataset import Dataset
    from framework.data.normalize import Normalizer
    from framework.data.samples import TrainingSamples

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
        self.samples = make_samples(self, method.data_requirements(), method, device)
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
            "camera_size": self._camera_size(),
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


def build_training_data(config: ExperimentConfig) -> TrainingData:
    """Open the datasets of ``config.data`` (writing the synthetic one first if asked) and fit dimensions.

    Raises:
        InvalidInputError: A missing dataset, feature or camera; a state/action too wide for the backbone.
    """
    from framework.data.dataset import open_dataset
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
    dataset = open_dataset(root)
    own = not data.demo_dataset or Path(data.demo_dataset).resolve() == Path(data.dataset).resolve()
    demo_dataset = None if own else open_dataset(Path(data.demo_dataset))  # the same path: its own episodes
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


class MethodSamples(Dataset):
    """Training samples plus what a method adds: normalized extra features and cached video features.

    Args:
        base: The training samples.
        normalizer: Normalizes the features named in ``normalized``.
        normalized: ``{sample key: dataset feature}`` of extras to normalize.
        feature_files: ``{robot episode: cached demo-feature file}``; each sample then carries
            ``demo_features`` ``(N, C)`` float32 (None: no cached features).
        max_cached: Feature tensors kept in memory per process.
        robot_feature_files: ``{robot episode: cached feature file of its own video}``; each sample then
            carries ``robot_features`` ``(N, C)`` float32 (None: no cached robot-video features).
        frame_labels: ``{name: (offset, {robot episode: label table file or (T, ...) tensor})}``; each
            sample then carries row ``t`` of its episode's table as ``name`` and ``name + "_is_pad"``
            (``t + offset >= T``) (see :class:`framework.core.method.FramePairLabels`).
    """

    def __init__(
        self,
        base: TrainingSamples,
        normalizer: Normalizer,
        normalized: dict[str, str],
        feature_files: dict[int, Path] | None,
        max_cached: int = 64,
        robot_feature_files: dict[int, Path] | None = None,
        frame_labels: dict[str, tuple[int, dict[int, Path | torch.Tensor]]] | None = None,
    ) -> None:
        self.base = base
        self.normalizer = normalizer
        self.normalized = normalized
        self.feature_files = feature_files
        self.robot_feature_files = robot_feature_files
        self.frame_labels = frame_labels or {}
        self.max_cached = max_cached
        self._features: OrderedDict[Path, torch.Tensor] = OrderedDict()

    def __len__(self) -> int:
        return len(self.base)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_features"] = OrderedDict()
        return state

    def _read(self, path: Path) -> torch.Tensor:
        """Features of one cache file (LRU in memory, safetensors on disk)."""
        from framework.data.demo_cache import read_feature_file

        cached = self._features.get(path)
        if cached is None:
            cached = read_feature_file(path)
            self._features[path] = cached
            while len(self._features) > self.max_cached:
                self._features.popitem(last=False)
        else:
            self._features.move_to_end(path)
        return cached

    def demo_features(self, episode: int) -> torch.Tensor:
        """Cached demo features ``(N, C)`` of robot ``episode``."""
        assert self.feature_files is not None
        return self._read(self.feature_files[episode])

    def robot_features(self, episode: int) -> torch.Tensor:
        """Cached features ``(N, C)`` of robot ``episode``'s own video."""
        assert self.robot_feature_files is not None
        return self._read(self.robot_feature_files[episode])

    def __getitem__(self, index: int) -> dict[str, Any]:
        sample = self.base[index]
        for name, feature in self.normalized.items():
            sample[name] = torch.as_tensor(self.normalizer.normalize(feature, sample[name].numpy()))
        episode = int(sample["episode_index"])
        if self.feature_files is not None:
            sample["demo_features"] = self.demo_features(episode)
        if self.robot_feature_files is not None:
            sample["robot_features"] = self.robot_features(episode)
        if self.frame_labels:
            t = int(sample["frame_index"])
            for name, (offset, tables) in self.frame_labels.items():
                table = tables[episode]
                if isinstance(table, Path):
                    table = self._read(table)
                sample[name] = table[t].clone()
                sample[f"{name}_is_pad"] = torch.tensor(t + offset >= table.shape[0])
        return sample


def _encode_once(
    encoder: torch.nn.Module,
    cache_dir: Path,
    key: str,
    sources: dict[int, tuple[Path, int]],
    frames_of: Callable[[int], torch.Tensor],
    device: torch.device | str,
    what: str,
) -> dict[int, Path]:
    """Encode every video of ``sources`` once into the feature cache (skipping cached ones).

    Args:
        encoder: The frozen encoder, ``(1, T, 3, H, W)`` uint8 -> ``(1, N, C)``.
        cache_dir: The feature cache root.
        key: The cache key (the encoder's ``cache_key()`` folded with the video's selectors).
        sources: ``{robot episode: (dataset root, episode of that dataset)}`` of each sample episode's video.
        frames_of: ``(T, 3, H, W)`` uint8 video of a robot episode.
        device: Where the encoder runs.
        what: Name of the videos in logs ("demo", "robot video").

    Returns:
        ``{robot episode: feature file}``.
    """
    from tqdm.auto import tqdm

    from framework.data.demo_cache import DemoFeatureCache

    cache = DemoFeatureCache(cache_dir)
    files: dict[int, Path] = {}
    todo: dict[tuple[Path, int], list[int]] = {}
    for episode, (root, source_episode) in sources.items():
        files[episode] = cache.path(root, source_episode, key)
        if (root, source_episode) not in todo and cache.load(root, source_episode, key) is None:
            todo.setdefault((root, source_episode), []).append(episode)
    if todo:
        encoder.to(device)
        log.info("encoding %d %s(s) once; features cached under %s", len(todo), what, cache.root)
        for (root, source_episode), episodes in tqdm(todo.items(), desc=f"{what} features", unit=what):
            frames = frames_of(episodes[0]).unsqueeze(0).to(device)
            with torch.no_grad():
                features = encoder(frames)[0]
            cache.save(root, source_episode, key, features.cpu())
    # Every consumer reads the stored (fp16-rounded) values, so cached runs are reproducible run to run.
    return files


def _precompute_demo_features(
    samples: TrainingSamples, encoder: torch.nn.Module, cache_dir: Path, device: torch.device | str
) -> dict[int, Path]:
    """Encode every demo paired with ``samples``' episodes once (skipping cached ones)."""
    from framework.data.demo_cache import demo_feature_key

    assert samples.demo is not None
    key = demo_feature_key(encoder.cache_key(), samples.demo_camera, samples.demo.image_size)
    sources = {}
    for episode in samples.episode_indices:
        source, demo_episode = samples.demo_source(episode)
        sources[episode] = (source.root, demo_episode)
    return _encode_once(encoder, cache_dir, key, sources, samples.demo_frames, device, "demo")


def _precompute_robot_features(
    samples: TrainingSamples, encoder: torch.nn.Module, cache_dir: Path, device: torch.device | str
) -> dict[int, Path]:
    """Encode the own video of every robot episode of ``samples`` once (skipping cached ones).

    The key folds in the camera, the loader resize and a ``video="robot"`` marker, so these files never
    alias demo features of the same dataset and episode.
    """
    from framework.data.demo_cache import feature_key

    assert samples.robot_video is not None
    key = feature_key(
        encoder.cache_key(),
        camera=samples.robot_camera,
        image_size=samples.robot_video.image_size,
        video="robot",
    )
    sources = {episode: (samples.dataset.root, episode) for episode in samples.episode_indices}
    return _encode_once(encoder, cache_dir, key, sources, samples.robot_frames, device, "robot video")


def _label_table(
    dataset: Dataset,
    camera: str,
    episode: int,
    request: FramePairLabels,
    labeller: torch.nn.Module,
    device: torch.device | str,
    progress: Any,
) -> torch.Tensor:
    """``(T, ...)`` float32: ``labeller(o_t, o_{min(t + offset, T - 1)})`` for every frame ``t``."""
    from framework.data.demos import resize_frames

    length = dataset.episode(episode).length
    rows = []
    for start in range(0, length, request.batch_size):
        first = np.arange(start, min(start + request.batch_size, length))
        last = np.minimum(first + request.offset, length - 1)  # the past-the-end clamp of the data layer
        needed = np.unique(np.concatenate([first, last]))
        frames = resize_frames(dataset.read_frames(camera, episode, needed), request.image_size)
        pick = (
            torch.from_numpy(np.searchsorted(needed, first)),
            torch.from_numpy(np.searchsorted(needed, last)),
        )
        with torch.no_grad():
            labels = labeller(frames[pick[0]].to(device), frames[pick[1]].to(device))
        if labels.shape[0] != len(first) or not labels.is_floating_point():
            raise ValueError(
                f"frame labeller {request.name!r} returned {labels.dtype} {tuple(labels.shape)} for "
                f"{len(first)} frame pairs; expected float (B, ...)"
            )
        rows.append(labels.detach().float().cpu())
        progress.update(len(first))
    return torch.cat(rows)


def _precompute_frame_labels(
    samples: TrainingSamples,
    request: FramePairLabels,
    labeller: torch.nn.Module,
    cache_dir: Path | None,
    device: torch.device | str,
) -> dict[int, Path | torch.Tensor]:
    """Label every frame of every robot episode of ``samples`` once (see :class:`FramePairLabels`).

    Args:
        samples: The training samples (their dataset, episodes and cameras).
        request: What to label.
        labeller: The method's frozen labeller (:meth:`~framework.core.method.Method.frame_labeller`).
        cache_dir: The feature cache root; tables are read from and written to it (atomically, float32).
            None: computed for this run and kept in memory.
        device: Where the labeller runs.

    Returns:
        ``{robot episode: table file}`` (with a cache) or ``{robot episode: (T, ...) float32 table}``.
    """
    from tqdm.auto import tqdm

    from framework.data.demo_cache import DemoFeatureCache, frame_label_key

    dataset = samples.dataset
    camera = request.camera if request.camera is not None else samples.cameras[0]
    if camera not in dataset.camera_keys:
        from framework.core.errors import did_you_mean

        raise InvalidInputError(
            f"{dataset.root}: no camera {camera!r} for the frame labels {request.name!r}"
            f"{did_you_mean(camera, dataset.camera_keys)}; cameras: {', '.join(dataset.camera_keys)}"
        )
    if request.offset < 0 or request.batch_size < 1:
        raise ValueError(f"FramePairLabels {request.name!r}: offset must be >= 0 and batch_size >= 1")
    cache = DemoFeatureCache(cache_dir) if cache_dir is not None else None
    key = frame_label_key(labeller.cache_key(), camera, request.offset, request.image_size)
    tables: dict[int, Path | torch.Tensor] = {}
    todo = []
    for episode in samples.episode_indices:
        if cache is not None:
            hit = cache.load(dataset.root, episode, key)
            if hit is not None and hit.shape[0] == dataset.episode(episode).length:
                tables[episode] = cache.path(dataset.root, episode, key)
                continue
        todo.append(episode)
    if not todo:
        return tables
    frames = sum(dataset.episode(e).length for e in todo)
    where = (
        f"cached under {cache.root}" if cache is not None else "kept in memory (data.cache_demo_features off)"
    )
    log.info("labelling %d frames of %d episode(s) once for %r; %s", frames, len(todo), request.name, where)
    labeller.to(device)
    began = time.perf_counter()
    with tqdm(total=frames, desc=f"{request.name} labels", unit="frame") as progress:
        for episode in todo:
            table = _label_table(dataset, camera, episode, request, labeller, device, progress)
            if cache is not None:
                tables[episode] = cache.save(dataset.root, episode, key, table, half=False)
            else:
                tables[episode] = table
    log.info("labelled %d frames for %r in %.1f s", frames, request.name, time.perf_counter() - began)
    return tables


def make_samples(
    data: TrainingData,
    requirements: DataRequirements,
    method: Method | None = None,
    device: torch.device | str = "cpu",
) -> Dataset:
    """Training samples of ``data`` carrying what ``requirements`` asks for.

    When the method has a cacheable (frozen) demo encoder and ``data.cache_demo_features`` is on, every
    demo is encoded once before training, its features are cached on disk and the samples carry
    ``demo_features`` instead of ``demo_frames``; a requested robot video likewise becomes
    ``robot_features`` instead of ``robot_frames``. Requested frame labels
    (:class:`~framework.core.method.FramePairLabels`) are computed once per robot episode before training
    (cached on disk with ``data.cache_demo_features``, else in memory) and looked up per sample.
    """
    from framework.data.normalize import Normalizer
    from framework.data.samples import SAMPLE_KEYS, TrainingSamples

    cfg = data.config
    demo, pair, robot = requirements.demo, requirements.demo_pair, requirements.robot_video
    missing = [x.feature for x in requirements.extra if x.feature not in data.dataset.features]
    if missing:
        hint = ""
        if any(m.startswith("observation.trace") for m in missing):
            hint = f"; compute trace labels with `dcvla data add-traces {data.dataset.root}`"
        raise InvalidInputError(
            f"{data.dataset.root / 'meta' / 'info.json'}: the method needs feature(s) {missing} that the "
            f"dataset lacks{hint}"
        )
    extra = list(requirements.extra)
    normalized = {x.name: x.feature for x in requirements.extra if x.normalize}
    if normalized:
        modes = {**data.normalizer.modes, **{f: cfg.data.normalization for f in normalized.values()}}
        try:
            data.normalizer = Normalizer(data.dataset.stats, modes)
        except KeyError as exc:
            raise InvalidInputError(f"{data.dataset.root / 'meta' / 'stats.json'}: {exc.args[0]}") from exc
    label_names = [r.name for r in requirements.frame_labels]
    taken = {*SAMPLE_KEYS, *(n for x in requirements.extra for n in (x.name, f"{x.name}_is_pad"))}
    clash = sorted({n for n in label_names if n in taken or label_names.count(n) > 1})
    if clash:
        raise InvalidInputError(f"frame-label keys {clash} collide with other sample keys")
    if requirements.frame_labels and method is None:
        raise ValueError("frame labels need the method (its frame_labeller)")
    encoder = method.cacheable_demo_encoder() if method is not None else None
    use_cache = demo is not None and encoder is not None and cfg.data.cache_demo_features
    use_robot_cache = robot is not None and encoder is not None and cfg.data.cache_demo_features

    def build(demo_request: DemoVideo | None, robot_request: DemoVideo | None) -> TrainingSamples:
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
                demo=demo_request,
                robot_video=robot_request,
                demo_pair=pair,
                demo_dataset=data.demo_dataset,
            )
        except (KeyError, ValueError) as exc:
            message = exc.args[0] if exc.args else str(exc)
            raise InvalidInputError(f"data: {message}") from exc

    from framework.data.demo_cache import default_cache_dir

    cache_dir = Path(cfg.data.demo_cache_dir) if cfg.data.demo_cache_dir else default_cache_dir()
    feature_files = robot_files = None
    if use_cache or use_robot_cache:
        full = build(demo, robot)
        if use_cache:
            feature_files = _precompute_demo_features(full, encoder, cache_dir, device)
        if use_robot_cache:
            robot_files = _precompute_robot_features(full, encoder, cache_dir, device)
        base = build(None if use_cache else demo, None if use_robot_cache else robot)
    else:
        base = build(demo, robot)
    labels: dict[str, tuple[int, dict[int, Path | torch.Tensor]]] = {}
    for request in requirements.frame_labels:
        assert method is not None
        label_cache = cache_dir if cfg.data.cache_demo_features else None
        tables = _precompute_frame_labels(
            base, request, method.frame_labeller(request.name), label_cache, device
        )
        labels[request.name] = (request.offset, tables)
    if not normalized and feature_files is None and robot_files is None and not labels:
        return base
    return MethodSamples(
        base, data.normalizer, normalized, feature_files, robot_feature_files=robot_files, frame_labels=labels
    )
