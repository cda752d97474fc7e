"""Training samples: one per frame of the chosen episodes, as a picklable torch Dataset.

Sample ``i`` is frame ``t`` of episode ``e`` (frames of the chosen episodes, in order). Its dict has exactly:

- ``"images"``: uint8 (V, 3, H, W), the cameras at ``t`` in the order given; ``"image_mask"``: bool (V,),
  all True (the views exist; a batch of mixed embodiments may mask some);
- ``"state"``: float32 (S,), normalized; ``"actions"``: float32 (H, A), normalized, actions ``t .. t+H-1``;
  ``"action_is_pad"``: bool (H,);
- ``"instruction"``: str (the task of frame ``t``); ``"embodiment_id"``, ``"episode_index"``,
  ``"frame_index"``: int64 scalar tensors;
- per :class:`~framework.core.method.ExtraFeature`: ``name`` (K, D) float32 (K, 3, H, W uint8 for a camera
  feature) and ``{name}_is_pad`` bool (K,), raw values (not normalized here);
- with a ``demo`` (:class:`~framework.core.method.DemoVideo`): ``"demo_frames"`` uint8 (num_frames, 3, h, w),
  sampled by :class:`framework.data.demos.DemoProcessor`;
- with a ``demo_pair`` (:class:`~framework.core.method.DemoFramePair`): ``"demo_pair"`` uint8 (2, 3, h, w),
  the paired demo's frames at :func:`demo_pair_indices` of ``t``;
- with a ``robot_video`` (a :class:`~framework.core.method.DemoVideo`, training only): ``"robot_frames"``
  uint8 (num_frames, 3, h, w), the robot episode's own video from one of its cameras, sampled like the demo.

The request types are the method API's (:mod:`framework.core.method`): there is no second vocabulary.

**Past-the-end rule.** An index outside the episode (``t + k >= length``, or ``< 0`` for a negative extra
offset) is clamped to the nearest frame of the episode (the last one past the end) and flagged True in
the ``*_is_pad`` mask: padded action rows repeat the last action and losses should mask them.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from framework.core.errors import DatasetError, did_you_mean
from framework.core.keys import (
    ACTION_IS_PAD,
    ACTIONS,
    DEMO_FRAMES,
    DEMO_PAIR,
    EMBODIMENT_ID,
    EPISODE_INDEX,
    FRAME_INDEX,
    IMAGE_MASK,
    IMAGES,
    INSTRUCTION,
    ROBOT_FRAMES,
    STATE,
)
from framework.core.method import DataRequirements, DemoFramePair, DemoVideo, ExtraFeature
from framework.data.demo_cameras import dataset_episode_names
from framework.data.demos import DemoProcessor, resize_frames
from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.normalize import Normalizer

SAMPLE_KEYS = (  # the keys of every sample, besides extras
    IMAGES,
    IMAGE_MASK,
    STATE,
    ACTIONS,
    ACTION_IS_PAD,
    INSTRUCTION,
    EMBODIMENT_ID,
    EPISODE_INDEX,
    FRAME_INDEX,
    DEMO_FRAMES,
    ROBOT_FRAMES,
    DEMO_PAIR,
)
PAIRING_FILE = "pairing.json"  # meta/ file of a demo dataset: {"paired_with", "pairs": [[demo, robot]]}


def demo_pair_indices(
    t: int, robot_length: int, demo_length: int, interval: int, mapping: str = "progress"
) -> tuple[int, int]:
    """Demo frame indices ``(j, j')`` for robot step ``t``.

    ``progress``: ``j = round(t / (L_robot - 1) * (L_demo - 1))`` (``j = 0`` for a one-frame robot
    episode); ``raw``: ``j = t``. Both clamp ``j`` to ``[0, L_demo - 1]``; ``j' = min(j + interval,
    L_demo - 1)``: the interval counts demo frames, unscaled, in both modes (the ISD saw k-frame pairs).

    Args:
        t: Robot step (``>= 0``; steps past the robot episode clamp to the demo's last frame).
        robot_length: ``L_robot`` frames of the robot episode (or its expected length at inference).
        demo_length: ``L_demo`` frames of the demo.
        interval: ``k``.
        mapping: ``"progress"`` or ``"raw"``.

    Returns:
        ``(j, j')`` with ``0 <= j <= j' <= L_demo - 1``.
    """
    if mapping == "progress":
        j = round(t / (robot_length - 1) * (demo_length - 1)) if robot_length > 1 else 0
    elif mapping == "raw":
        j = t
    else:
        raise ValueError(f"unknown demo-pair mapping {mapping!r} (expected 'progress' or 'raw')")
    j = min(max(int(j), 0), demo_length - 1)
    return j, min(j + int(interval), demo_length - 1)


def load_pairing(demo: LeRobotV3Dataset, robot: LeRobotV3Dataset) -> dict[int, int]:
    """Read a demo dataset's ``meta/pairing.json``.

    Args:
        demo: The demonstration dataset.
        robot: The robot dataset it pairs with (for range checks).

    Returns:
        ``{robot_episode: demo_episode}`` (the first listed demo when a robot episode has several).
    """
    path = demo.root / "meta" / PAIRING_FILE
    data = demo.read_meta_json(PAIRING_FILE)
    if data is None:
        raise DatasetError(path, "missing: a demo dataset of another embodiment needs meta/pairing.json")
    pairs = data.get("pairs") if isinstance(data, dict) else None
    if not isinstance(pairs, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(i, int) for i in p) for p in pairs
    ):
        raise DatasetError(
            path, "expected {'paired_with': str, 'pairs': [[demo_episode, robot_episode], ...]}"
        )
    mapping: dict[int, int] = {}
    for demo_ep, robot_ep in pairs:
        if not 0 <= demo_ep < demo.num_episodes:
            raise DatasetError(path, f"pair {[demo_ep, robot_ep]}: demo episode {demo_ep} does not exist")
        if not 0 <= robot_ep < robot.num_episodes:
            raise DatasetError(path, f"pair {[demo_ep, robot_ep]}: robot episode {robot_ep} does not exist")
        mapping.setdefault(robot_ep, demo_ep)
    return mapping


def pair_episodes(
    robot: LeRobotV3Dataset, demo: LeRobotV3Dataset | None, episodes: Sequence[int]
) -> dict[int, tuple[LeRobotV3Dataset, int]]:
    """``{robot episode: (demo dataset, demo episode)}``: each episode's paired demonstration.

    Args:
        robot: The robot dataset.
        demo: The paired demo dataset (its ``meta/pairing.json`` says which demo goes with which robot
            episode), or None: every robot episode is its own demo.
        episodes: The robot episodes.

    Raises:
        DatasetError: A missing or malformed pairing file, or a robot episode without a demo.
    """
    if demo is None:
        return {int(e): (robot, int(e)) for e in episodes}
    pairing = load_pairing(demo, robot)
    missing = [int(e) for e in episodes if e not in pairing]
    if missing:
        raise DatasetError(
            demo.root / "meta" / PAIRING_FILE, f"robot episode {missing[0]} has no paired demo episode"
        )
    return {int(e): (demo, pairing[e]) for e in episodes}


class TrainingSamples(Dataset):
    """Frames of a LeRobot v3.0 dataset as normalized training samples.

    Args:
        dataset: The robot dataset.
        cameras: Camera features fed as ``images``, in order (all of the same size).
        state_key: Proprioceptive state feature.
        action_key: Action feature.
        action_horizon: H, actions per chunk.
        normalizer: Normalizes ``state_key`` and ``action_key``.
        embodiment_id: Value of ``embodiment_id`` in every sample.
        episodes: Episode indices to use (None: all).
        extra: Extra features at offsets (their ``normalize`` flag is applied by the caller).
        demo: Demo video request (None: no ``demo_frames``).
        robot_video: Request for the robot episode's own video (None: no ``robot_frames``; its camera
            defaults to the first of ``cameras``).
        cache_episodes: Episodes whose numeric columns stay cached per process.
        demo_pair: Demo frame-pair request (None: no ``demo_pair``).
        demo_dataset: The paired demo dataset, paired through its ``meta/pairing.json`` (None: each robot
            episode is its own demo).
        demo_cameras: ``data.demo_cameras``: ``{task or instruction: demo camera}``; a robot episode whose
            names (:func:`framework.data.demo_cameras.episode_names`) it maps reads its demo (and demo
            pairs) from that camera, the others from the request's camera or the demo dataset's first.
    """

    def __init__(
        self,
        dataset: LeRobotV3Dataset,
        cameras: Sequence[str],
        state_key: str,
        action_key: str,
        action_horizon: int,
        normalizer: Normalizer,
        embodiment_id: int,
        episodes: Sequence[int] | None = None,
        extra: Sequence[ExtraFeature] = (),
        demo: DemoVideo | None = None,
        robot_video: DemoVideo | None = None,
        cache_episodes: int = 256,
        demo_pair: DemoFramePair | None = None,
        demo_dataset: LeRobotV3Dataset | None = None,
        demo_cameras: Mapping[str, str] | None = None,
    ) -> None:
        self.dataset = dataset
        self.demo_cameras = dict(demo_cameras or {})
        self.cameras = list(cameras)
        self.state_key, self.action_key = state_key, action_key
        self.action_horizon = int(action_horizon)
        self.normalizer = normalizer
        self.embodiment_id = int(embodiment_id)
        self.extra = list(extra)
        self.demo = demo
        self.robot_video = robot_video
        self.demo_pair = demo_pair
        self.demo_dataset = demo_dataset
        self.cache_episodes = cache_episodes
        self._check_keys()
        self.episode_indices = (
            list(range(dataset.num_episodes)) if episodes is None else [int(e) for e in episodes]
        )
        for e in self.episode_indices:
            if not 0 <= e < dataset.num_episodes:
                raise ValueError(
                    f"episode {e} does not exist in {dataset.root} ({dataset.num_episodes} episodes)"
                )
        lengths = np.array([dataset.episode(e).length for e in self.episode_indices], dtype=np.int64)
        self._starts = np.concatenate([[0], np.cumsum(lengths)])
        self._demo_of: dict[int, tuple[LeRobotV3Dataset, int]] = {}
        if demo is not None:
            if demo.num_frames < 1:
                raise ValueError(f"DemoVideo.num_frames must be >= 1, got {demo.num_frames}")
            self._demo_processor = DemoProcessor.for_video(demo, self.demo_cameras)
            self._demo_camera, self._demo_of = self._pair_demos(self._demo_processor)
        if demo_pair is not None:
            if demo_pair.interval < 0:
                raise ValueError(f"DemoFramePair.interval must be >= 0, got {demo_pair.interval}")
            pair_processor = DemoProcessor.for_method(
                DataRequirements(demo_pair=demo_pair), self.demo_cameras
            )
            self._pair_camera, self._pair_of = self._pair_demos(pair_processor)
        if robot_video is not None:
            self._setup_robot_video(robot_video)
        self._cache: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()
        self._demo_cache: OrderedDict[int, torch.Tensor] = OrderedDict()
        self._robot_cache: OrderedDict[int, torch.Tensor] = OrderedDict()

    def _check_keys(self) -> None:
        ds = self.dataset
        if not self.cameras:
            raise ValueError("at least one camera is needed")
        for key in self.cameras:
            if key not in ds.camera_keys:
                raise KeyError(f"{ds.root}: no camera {key!r}{did_you_mean(key, ds.camera_keys)}")
        shapes = {tuple(ds.features[k]["shape"]) for k in self.cameras}
        if len(shapes) > 1:
            raise ValueError(f"cameras {self.cameras} have different sizes {sorted(shapes)}; they must match")
        for key in (self.state_key, self.action_key, *(x.feature for x in self.extra)):
            if key not in ds.features:
                raise KeyError(f"{ds.root}: no feature {key!r}{did_you_mean(key, ds.features)}")
        for key in (self.state_key, self.action_key):
            if key not in self.normalizer:
                raise ValueError(f"the normalizer does not handle {key!r}")
        if self.action_horizon < 1:
            raise ValueError(f"action_horizon must be >= 1, got {self.action_horizon}")
        names = [n for x in self.extra for n in (x.name, f"{x.name}_is_pad")]
        clash = sorted({n for n in names if n in SAMPLE_KEYS or names.count(n) > 1})
        if clash:
            raise ValueError(f"extra sample keys {clash} collide with other sample keys")

    def _pair_demos(
        self, processor: DemoProcessor
    ) -> tuple[dict[int, str], dict[int, tuple[LeRobotV3Dataset, int]]]:
        """``{robot episode: demo camera}`` and ``{robot episode: (demo dataset, demo episode)}``.

        Each robot episode's camera is ``processor.camera_of`` the robot episode's names (its paired demo
        shows the same task).
        """
        demo_dataset = self.demo_dataset
        source = demo_dataset if demo_dataset is not None else self.dataset
        names = dataset_episode_names(self.dataset) if self.demo_cameras else None
        cameras = {
            e: processor.camera_of(source, names=names[e] if names is not None else ())
            for e in self.episode_indices
        }
        return cameras, pair_episodes(self.dataset, demo_dataset, self.episode_indices)

    def _setup_robot_video(self, request: DemoVideo) -> None:
        if request.num_frames < 1:
            raise ValueError(f"robot_video num_frames must be >= 1, got {request.num_frames}")
        self._robot_processor = DemoProcessor.for_video(request)
        self._robot_camera = self._robot_processor.camera_of(self.dataset, default=self.cameras[0])

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for name in ("_cache", "_demo_cache", "_robot_cache"):
            state[name] = OrderedDict()
        return state

    def __len__(self) -> int:
        return int(self._starts[-1])

    @property
    def state_dim(self) -> int:
        """S, the state size."""
        return int(self.dataset.features[self.state_key]["shape"][0])

    @property
    def action_dim(self) -> int:
        """A, the action size."""
        return int(self.dataset.features[self.action_key]["shape"][0])

    def locate(self, index: int) -> tuple[int, int]:
        """``(episode_index, frame_index)`` of sample ``index``."""
        if not 0 <= index < len(self):
            raise IndexError(f"sample {index} out of range ({len(self)} samples)")
        pos = int(np.searchsorted(self._starts, index, side="right")) - 1
        return self.episode_indices[pos], int(index - self._starts[pos])

    def _episode(self, episode: int) -> dict[str, np.ndarray]:
        cached = self._cache.get(episode)
        if cached is not None:
            self._cache.move_to_end(episode)
            return cached
        numeric = [x.feature for x in self.extra if x.feature not in self.dataset.camera_keys]
        keys = list(dict.fromkeys([self.state_key, self.action_key, "task_index", *numeric]))
        cols = self.dataset.read_columns(episode, keys)
        cached = {k: v.astype(np.float32) if k not in ("task_index",) else v for k, v in cols.items()}
        cached["__state"] = self.normalizer.normalize(self.state_key, cols[self.state_key].astype(np.float32))
        cached["__actions"] = self.normalizer.normalize(
            self.action_key, cols[self.action_key].astype(np.float32)
        )
        self._cache[episode] = cached
        while len(self._cache) > self.cache_episodes:
            self._cache.popitem(last=False)
        return cached

    def demo_camera_of(self, episode: int) -> str:
        """The demo dataset's camera robot ``episode``'s demo frames come from (needs a demo request)."""
        if self.demo is None:
            raise RuntimeError("these samples were built without a demo request")
        return self._demo_camera[episode]

    def demo_source(self, episode: int) -> tuple[LeRobotV3Dataset, int]:
        """The dataset and episode index of the demo paired with robot ``episode`` (needs a demo request)."""
        if self.demo is None:
            raise RuntimeError("these samples were built without a demo request")
        return self._demo_of[episode]

    def demo_frames(self, episode: int) -> torch.Tensor:
        """uint8 ``(num_frames, 3, h, w)``: the demo paired with robot ``episode``, sampled as requested."""
        if self.demo is None:
            raise RuntimeError("these samples were built without a demo request")
        return self._demo_frames(episode)

    def _demo_frames(self, episode: int) -> torch.Tensor:
        cached = self._demo_cache.get(episode)
        if cached is None:
            source, demo_ep = self._demo_of[episode]
            cached = self._demo_processor.from_dataset(source, demo_ep, self._demo_camera[episode])
            self._demo_cache[episode] = cached
            while len(self._demo_cache) > 32:
                self._demo_cache.popitem(last=False)
        return cached

    @property
    def robot_camera(self) -> str:
        """The robot dataset's camera the robot video comes from (needs a robot-video request)."""
        if self.robot_video is None:
            raise RuntimeError("these samples were built without a robot-video request")
        return self._robot_camera

    def robot_frames(self, episode: int) -> torch.Tensor:
        """uint8 ``(num_frames, 3, h, w)``: robot ``episode``'s own video, sampled as requested."""
        if self.robot_video is None:
            raise RuntimeError("these samples were built without a robot-video request")
        cached = self._robot_cache.get(episode)
        if cached is None:
            cached = self._robot_processor.from_dataset(self.dataset, episode, self._robot_camera)
            self._robot_cache[episode] = cached
            while len(self._robot_cache) > 32:
                self._robot_cache.popitem(last=False)
        return cached

    def demo_pair_frames(self, episode: int, t: int) -> torch.Tensor:
        """uint8 ``(2, 3, h, w)``: the paired demo's frames at :func:`demo_pair_indices` of step ``t``."""
        request = self.demo_pair
        if request is None:
            raise RuntimeError("these samples were built without a demo-pair request")
        source, demo_ep = self._pair_of[episode]
        idx = demo_pair_indices(
            t,
            self.dataset.episode(episode).length,
            source.episode(demo_ep).length,
            request.interval,
            request.mapping,
        )
        unique, inverse = np.unique(np.asarray(idx, dtype=np.int64), return_inverse=True)
        return resize_frames(
            source.read_frames(self._pair_camera[episode], demo_ep, unique)[inverse], request.image_size
        )

    @staticmethod
    def _window(t: int, offsets: np.ndarray, length: int) -> tuple[np.ndarray, np.ndarray]:
        idx = t + offsets
        return np.clip(idx, 0, length - 1), (idx < 0) | (idx >= length)

    def __getitem__(self, index: int) -> dict[str, Any]:
        episode, t = self.locate(int(index))
        data = self._episode(episode)
        length = len(data["__state"])
        images = np.concatenate([self.dataset.read_frames(key, episode, [t]) for key in self.cameras])
        # layout changes happen in numpy: torch's intra-op threads stall on busy cores for such small copies
        rows, pad = self._window(t, np.arange(self.action_horizon), length)
        sample: dict[str, Any] = {
            IMAGES: torch.from_numpy(np.ascontiguousarray(images.transpose(0, 3, 1, 2))),
            IMAGE_MASK: torch.ones(len(self.cameras), dtype=torch.bool),
            STATE: torch.from_numpy(np.ascontiguousarray(data["__state"][t], dtype=np.float32)),
            ACTIONS: torch.from_numpy(np.ascontiguousarray(data["__actions"][rows], dtype=np.float32)),
            ACTION_IS_PAD: torch.from_numpy(pad),
            INSTRUCTION: self.dataset.tasks[int(data["task_index"][t])],
            EMBODIMENT_ID: torch.tensor(self.embodiment_id, dtype=torch.int64),
            EPISODE_INDEX: torch.tensor(episode, dtype=torch.int64),
            FRAME_INDEX: torch.tensor(t, dtype=torch.int64),
        }
        for x in self.extra:
            rows, pad = self._window(t, np.asarray(x.offsets, dtype=np.int64), length)
            if x.feature in self.dataset.camera_keys:
                unique, inverse = np.unique(rows, return_inverse=True)
                frames = self.dataset.read_frames(x.feature, episode, unique)[inverse]
                sample[x.name] = torch.from_numpy(np.ascontiguousarray(frames.transpose(0, 3, 1, 2)))
            else:
                sample[x.name] = torch.from_numpy(np.ascontiguousarray(data[x.feature][rows]))
            sample[f"{x.name}_is_pad"] = torch.from_numpy(pad)
        if self.demo is not None:
            sample[DEMO_FRAMES] = self._demo_frames(episode)
        if self.robot_video is not None:
            sample[ROBOT_FRAMES] = self.robot_frames(episode)
        if self.demo_pair is not None:
            sample[DEMO_PAIR] = self.demo_pair_frames(episode, t)
        return sample
