"""What a method adds to the training samples: normalized extras, cached video features, frame labels.

:func:`method_samples` turns the plain :class:`~framework.data.samples.TrainingSamples` into the samples a
method trains on, from its :class:`~framework.core.method.DataRequirements`: demo (and robot-video)
features of a frozen, cacheable encoder computed once and cached on disk, frame-pair label tables computed
once per episode, extras normalized with the dataset statistics. It reads the opened datasets and the data
settings (:class:`SampleSource`), never an experiment file: the training-data builder
(:mod:`framework.training.data`) makes the :class:`SampleSource` of a run.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch.utils.data import Dataset

from framework.core.errors import InvalidInputError
from framework.core.keys import DEMO_FEATURES, EPISODE_INDEX, FRAME_INDEX, ROBOT_FEATURES

if TYPE_CHECKING:
    from framework.core.method import DataRequirements, DemoVideo, FramePairLabels, Method
    from framework.data.lerobot_v3 import LeRobotV3Dataset
    from framework.data.normalize import Normalizer
    from framework.data.samples import TrainingSamples

log = logging.getLogger(__name__)


@dataclass
class SampleSource:
    """The opened datasets and the data settings the samples are read with.

    Attributes:
        dataset: The robot dataset.
        demo_dataset: The paired demo dataset (None: each robot episode is its own demo).
        cameras: Camera keys fed as ``images``, in order.
        state_key: State feature.
        action_key: Action feature.
        action_horizon: H, actions per chunk.
        normalizer: State/action normalizer (extended with the extras a method asks to normalize).
        normalization: Normalization mode of those extras (``data.normalization``).
        embodiment_id: The samples' ``embodiment_id``.
        episodes: Robot episodes to use (None: all).
        cache_demo_features: Cache frozen-encoder features and frame labels on disk.
        cache_dir: The feature cache root.
        demo_cameras: ``data.demo_cameras``: ``{task or instruction: demo camera}`` (empty: none).
    """

    dataset: LeRobotV3Dataset
    demo_dataset: LeRobotV3Dataset | None
    cameras: Sequence[str]
    state_key: str
    action_key: str
    action_horizon: int
    normalizer: Normalizer
    normalization: str
    embodiment_id: int
    episodes: Sequence[int] | None
    cache_demo_features: bool
    cache_dir: Path
    demo_cameras: Mapping[str, str] = field(default_factory=dict)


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
        episode = int(sample[EPISODE_INDEX])
        if self.feature_files is not None:
            sample[DEMO_FEATURES] = self.demo_features(episode)
        if self.robot_feature_files is not None:
            sample[ROBOT_FEATURES] = self.robot_features(episode)
        if self.frame_labels:
            t = int(sample[FRAME_INDEX])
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
    """Encode every demo paired with ``samples``' episodes once (skipping cached ones).

    The cache key folds in each episode's demo camera (``data.demo_cameras`` may give tasks other views).
    """
    from framework.data.demo_cache import demo_feature_key

    assert samples.demo is not None
    by_camera: dict[str, dict[int, tuple[Path, int]]] = {}
    for episode in samples.episode_indices:
        source, demo_episode = samples.demo_source(episode)
        by_camera.setdefault(samples.demo_camera_of(episode), {})[episode] = (source.root, demo_episode)
    files: dict[int, Path] = {}
    for camera, sources in by_camera.items():
        key = demo_feature_key(encoder.cache_key(), camera, samples.demo.image_size)
        files.update(_encode_once(encoder, cache_dir, key, sources, samples.demo_frames, device, "demo"))
    return files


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
    dataset: LeRobotV3Dataset,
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


def method_samples(
    source: SampleSource,
    requirements: DataRequirements,
    method: Method | None = None,
    device: torch.device | str = "cpu",
) -> tuple[Dataset, Normalizer]:
    """Training samples of ``source`` carrying what ``requirements`` asks for.

    When the method has a cacheable (frozen) demo encoder and ``data.cache_demo_features`` is on, every
    demo is encoded once before training, its features are cached on disk and the samples carry
    ``demo_features`` instead of ``demo_frames``; a requested robot video likewise becomes
    ``robot_features`` instead of ``robot_frames``. Requested frame labels
    (:class:`~framework.core.method.FramePairLabels`) are computed once per robot episode before training
    (cached on disk with ``data.cache_demo_features``, else in memory) and looked up per sample.

    Returns:
        The samples and the normalizer they use (``source.normalizer``, extended with the extras the
        method asks to normalize: it is the one checkpoints store).
    """
    from framework.data.normalize import Normalizer
    from framework.data.samples import SAMPLE_KEYS, TrainingSamples

    demo, pair, robot = requirements.demo, requirements.demo_pair, requirements.robot_video
    missing = [x.feature for x in requirements.extra if x.feature not in source.dataset.features]
    if missing:
        hint = ""
        if any(m.startswith("observation.trace") for m in missing):
            hint = f"; compute trace labels with `dcvla data add-traces {source.dataset.root}`"
        raise InvalidInputError(
            f"{source.dataset.root / 'meta' / 'info.json'}: the method needs feature(s) {missing} that the "
            f"dataset lacks{hint}"
        )
    extra = list(requirements.extra)
    normalized = {x.name: x.feature for x in requirements.extra if x.normalize}
    normalizer = source.normalizer
    if normalized:
        modes = {**normalizer.modes, **{f: source.normalization for f in normalized.values()}}
        try:
            normalizer = Normalizer(source.dataset.stats, modes)
        except KeyError as exc:
            raise InvalidInputError(f"{source.dataset.root / 'meta' / 'stats.json'}: {exc.args[0]}") from exc
    label_names = [r.name for r in requirements.frame_labels]
    taken = {*SAMPLE_KEYS, *(n for x in requirements.extra for n in (x.name, f"{x.name}_is_pad"))}
    clash = sorted({n for n in label_names if n in taken or label_names.count(n) > 1})
    if clash:
        raise InvalidInputError(f"frame-label keys {clash} collide with other sample keys")
    if requirements.frame_labels and method is None:
        raise ValueError("frame labels need the method (its frame_labeller)")
    encoder = method.cacheable_demo_encoder() if method is not None else None
    use_cache = demo is not None and encoder is not None and source.cache_demo_features
    use_robot_cache = robot is not None and encoder is not None and source.cache_demo_features

    def build(demo_request: DemoVideo | None, robot_request: DemoVideo | None) -> TrainingSamples:
        try:
            return TrainingSamples(
                source.dataset,
                source.cameras,
                source.state_key,
                source.action_key,
                action_horizon=source.action_horizon,
                normalizer=normalizer,
                embodiment_id=source.embodiment_id,
                episodes=source.episodes,
                extra=extra,
                demo=demo_request,
                robot_video=robot_request,
                demo_pair=pair,
                demo_dataset=source.demo_dataset,
                demo_cameras=source.demo_cameras,
            )
        except (KeyError, ValueError) as exc:
            message = exc.args[0] if exc.args else str(exc)
            raise InvalidInputError(f"data: {message}") from exc

    cache_dir = source.cache_dir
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
        label_cache = cache_dir if source.cache_demo_features else None
        tables = _precompute_frame_labels(
            base, request, method.frame_labeller(request.name), label_cache, device
        )
        labels[request.name] = (request.offset, tables)
    if not normalized and feature_files is None and robot_files is None and not labels:
        return base, normalizer
    samples = MethodSamples(
        base, normalizer, normalized, feature_files, robot_feature_files=robot_files, frame_labels=labels
    )
    return samples, normalizer
