"""The one demo processor: how a method's demo request turns a demonstration into the frames it reads.

Training (:class:`framework.data.samples.TrainingSamples`), evaluation (:mod:`framework.evaluation.demos`),
the policy server (:mod:`framework.serving`), the MCAP exporter (``dcvla data export-mcap --run``) and the
benches all sample demos through :class:`DemoProcessor`, so a policy sees the same frames wherever the
demo comes from (a dataset episode or a video sent by a client):

* ``uniform`` (a :class:`~framework.core.method.DemoVideo` request): ``num_frames`` frames at
  :func:`uniform_frame_indices` of the demo, both ends included;
* ``all`` (a :class:`~framework.core.method.DemoFramePair` request only, e.g. UniSkill): every frame (the
  method builds its per-step pairs from the whole demo);
* ``none``: the method reads no demo.

Frames are resized to ``image_size`` with :func:`resize_frames` (bilinear, antialiased; None keeps the
size) and come out ``(T, 3, h, w)`` uint8. The camera is :meth:`DemoProcessor.camera_of`'s: the per-task
camera of ``data.demo_cameras`` (:mod:`framework.data.demo_cameras`), else the request's, else the demo
dataset's first.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import torch
import torch.nn.functional as F

from framework.core.errors import InvalidInputError, did_you_mean
from framework.data.demo_cameras import check_demo_cameras, mapped_camera

if TYPE_CHECKING:
    from framework.core.method import DataRequirements, DemoVideo
    from framework.data.lerobot_v3 import LeRobotV3Dataset

DemoMode = Literal["none", "uniform", "all"]
DEMO_MODES = ("none", "uniform", "all")


def uniform_frame_indices(length: int, num_frames: int) -> np.ndarray:
    """int64 ``(num_frames,)``: ``num_frames`` uniform steps over ``length`` frames, both ends included.

    ``round(linspace(0, L - 1, T))`` (rounding half to even, the rule the demo encoders' cache keys name);
    frames repeat when ``num_frames > length``.

    Raises:
        ValueError: ``length < 1`` or ``num_frames < 1``.
    """
    if length < 1 or num_frames < 1:
        raise ValueError(f"need length >= 1 and num_frames >= 1, got {length} and {num_frames}")
    return np.round(np.linspace(0, length - 1, num_frames)).astype(np.int64)


def resize_frames(frames: np.ndarray, size: int | tuple[int, int] | None) -> torch.Tensor:
    """uint8 ``(T, H, W, 3)`` -> uint8 ``(T, 3, h, w)`` (bilinear with antialiasing; None keeps H, W).

    ``size`` is ``h = w`` or ``(h, w)``.
    """
    hw = (size, size) if isinstance(size, int) else size
    if hw is None or frames.shape[1:3] == tuple(hw):
        return torch.from_numpy(np.ascontiguousarray(frames.transpose(0, 3, 1, 2)))
    tensor = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2)
    scaled = F.interpolate(
        tensor.float(), size=tuple(hw), mode="bilinear", antialias=True, align_corners=False
    )
    return scaled.round().clamp(0, 255).to(torch.uint8)


def pick_camera(dataset: LeRobotV3Dataset, camera: str | None, default: str | None = None) -> str:
    """``camera``, else ``default``, else the dataset's first camera, checked against ``dataset``.

    Raises:
        InvalidInputError: The dataset has no such camera (the message lists its cameras).
    """
    cameras = list(dataset.camera_keys)
    camera = camera if camera is not None else default
    if camera is None:
        camera = next(iter(cameras), None)
    if camera not in cameras:
        raise InvalidInputError(
            f"{dataset.root}: no demo camera {camera!r}{did_you_mean(str(camera), cameras)}; "
            f"cameras: {', '.join(cameras) or 'none'}"
        )
    return camera


@dataclass(frozen=True)
class DemoProcessor:
    """A demo request, resolved: which frames of a demonstration a method reads, and at which size.

    Attributes:
        mode: ``uniform``, ``all`` or ``none`` (see the module docstring).
        num_frames: ``T`` frames of ``uniform`` (None otherwise).
        image_size: Square side the frames are resized to (None: as recorded).
        camera: The demo camera asked for (None: the demo dataset's first camera, or the caller's default).
        demo_cameras: ``((task or instruction, camera), ...)``: ``data.demo_cameras``, the per-task camera
            that wins over ``camera`` for an episode it names.
    """

    mode: DemoMode = "none"
    num_frames: int | None = None
    image_size: int | None = None
    camera: str | None = None
    demo_cameras: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        if self.mode not in DEMO_MODES:
            raise ValueError(f"demo mode must be one of {DEMO_MODES}, got {self.mode!r}")
        if self.mode == "uniform" and (self.num_frames is None or self.num_frames < 1):
            raise ValueError(f"a uniform demo needs num_frames >= 1, got {self.num_frames}")

    @classmethod
    def for_method(
        cls, requirements: DataRequirements, demo_cameras: Mapping[str, str] | None = None
    ) -> DemoProcessor:
        """A method's demo processor: its ``demo`` video, else its ``demo_pair`` (whole demo), else none.

        Args:
            requirements: The method's data requirements.
            demo_cameras: ``data.demo_cameras`` (``{task or instruction: camera}``; None: none).
        """
        cameras = tuple(sorted((demo_cameras or {}).items()))
        if requirements.demo is not None:
            return cls.for_video(requirements.demo, demo_cameras)
        pair = requirements.demo_pair
        if pair is not None:
            return cls("all", None, pair.image_size, pair.camera, cameras)
        return cls()

    @classmethod
    def for_video(cls, request: DemoVideo, demo_cameras: Mapping[str, str] | None = None) -> DemoProcessor:
        """The processor of one video request (a demo with ``data.demo_cameras``, or a robot's own video)."""
        cameras = tuple(sorted((demo_cameras or {}).items()))
        return cls("uniform", int(request.num_frames), request.image_size, request.camera, cameras)

    @property
    def needs_demo(self) -> bool:
        """Whether the method reads a demo at all."""
        return self.mode != "none"

    def frame_indices(self, length: int) -> np.ndarray:
        """int64 indices of the frames read from a demo of ``length`` frames."""
        if self.mode == "uniform":
            assert self.num_frames is not None
            return uniform_frame_indices(length, self.num_frames)
        if self.mode == "all":
            return np.arange(length, dtype=np.int64)
        raise ValueError("this method reads no demo")

    def camera_of(
        self, dataset: LeRobotV3Dataset, default: str | None = None, names: Iterable[str] = ()
    ) -> str:
        """The camera of ``dataset`` the demo frames of an episode come from.

        The ``demo_cameras`` camera of the first of ``names`` it maps, else the request's camera, else
        ``default``, else the dataset's first camera.

        Args:
            dataset: The demo dataset (or the robot dataset, for a robot video).
            default: The camera when the request names none (None: the dataset's first camera).
            names: The episode's task name(s) and instruction, most specific first
                (:func:`framework.data.demo_cameras.episode_names`).

        Raises:
            InvalidInputError: ``data.demo_cameras`` names a camera the dataset does not have; the dataset
                has no such camera (both messages list its cameras).
        """
        if self.demo_cameras:
            check_demo_cameras(dict(self.demo_cameras), dataset.root, list(dataset.camera_keys))
        mapped = mapped_camera(dict(self.demo_cameras), names)
        return pick_camera(dataset, mapped if mapped is not None else self.camera, default)

    def from_video(self, video: np.ndarray) -> torch.Tensor:
        """The method's frames of a whole demo video.

        Args:
            video: ``(L, H, W, 3)`` uint8, every frame of the demonstration.

        Returns:
            ``(T, 3, h, w)`` uint8 (``T = num_frames`` for ``uniform``, ``L`` for ``all``).
        """
        return resize_frames(np.asarray(video)[self.frame_indices(len(video))], self.image_size)

    def from_dataset(self, dataset: LeRobotV3Dataset, episode: int, camera: str) -> torch.Tensor:
        """The method's frames of a dataset episode (only the frames needed are decoded).

        Args:
            dataset: The demo dataset.
            episode: Its episode index.
            camera: The camera (:meth:`camera_of`).

        Returns:
            ``(T, 3, h, w)`` uint8, equal to :meth:`from_video` of the episode's whole video.
        """
        idx = self.frame_indices(dataset.episode(episode).length)
        unique, inverse = np.unique(idx, return_inverse=True)
        return resize_frames(dataset.read_frames(camera, episode, unique)[inverse], self.image_size)
