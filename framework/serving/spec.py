"""What a served policy expects and returns: the facts behind the connect-time metadata."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from framework.data.demos import DemoMode, DemoProcessor

PROTOCOL = "dcvla-policy"
PROTOCOL_VERSION = 1
DEFAULT_PORT = 8000  # openpi's default
DEFAULT_MAX_MESSAGE_MB = 1024  # a demo video travels in one message; openpi's client sets no limit
CAMERA_PREFIX = "observation.images."  # ``front`` is accepted for ``observation.images.front``


class ProtocolError(ValueError):
    """A request the server rejects; the message names the field and what was expected.

    Args:
        field: The offending key (e.g. ``"state"``, ``"images['front']"``; ``""`` for the whole request).
        message: What was wrong and what was expected.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)


@dataclass(frozen=True)
class ServingSpec:
    """The served run's input and output contract.

    Attributes:
        run: Run name.
        method: Registered method name (``method.type``).
        checkpoint: Checkpoint directory served.
        step: Optimizer steps of that checkpoint.
        action_horizon: H, actions per chunk.
        action_dim: A, action size (dataset units).
        state_dim: S, state size (raw, unnormalized).
        cameras: Camera keys in training order (``data.cameras`` as resolved by training).
        image_size: ``(H, W)`` of the camera images the policy was trained on.
        demo_mode: ``"none"`` (the method uses no demo), ``"uniform"`` (``demo_num_frames`` frames sampled
            uniformly over the video, as in training) or ``"all"`` (every frame, e.g. UniSkill's per-frame
            skill table).
        demo_num_frames: Frames kept from a demo (``"uniform"`` only).
        demo_image_size: Square side demo frames are resized to (None: kept as sent).
        max_batch: Most step requests answered by one forward pass.
        demo_camera: The demo view of a task ``demo_cameras`` does not map (the method's demo camera, else
            the training demo dataset's first; None: not recorded by the run).
        demo_cameras: ``((task or instruction, camera), ...)``: the run's ``data.demo_cameras``.
    """

    run: str
    method: str
    checkpoint: str
    step: int
    action_horizon: int
    action_dim: int
    state_dim: int
    cameras: tuple[str, ...]
    image_size: tuple[int, int]
    demo_mode: DemoMode
    demo_num_frames: int | None
    demo_image_size: int | None
    max_batch: int = 1
    demo_camera: str | None = None
    demo_cameras: tuple[tuple[str, str], ...] = ()

    @property
    def needs_demo(self) -> bool:
        """Whether a reset must carry a demonstration video."""
        return self.demo_mode != "none"

    @property
    def demo_processor(self) -> DemoProcessor:
        """How a sent demo video becomes the method's demo frames: training's processor, rebuilt."""
        from framework.data.demos import DemoProcessor

        return DemoProcessor(self.demo_mode, self.demo_num_frames, self.demo_image_size)

    def demo_camera_for(self, task: str | None, prompt: str) -> str | None:
        """The demo view training read for an episode of ``task`` (if given) and instruction ``prompt``.

        As :meth:`framework.data.demos.DemoProcessor.camera_of`: the ``demo_cameras`` camera of the task,
        else of the instruction, else :attr:`demo_camera`.
        """
        from framework.data.demo_cameras import mapped_camera

        mapped = mapped_camera(dict(self.demo_cameras), [n for n in (task, prompt) if n])
        return mapped if mapped is not None else self.demo_camera

    def camera_aliases(self) -> dict[str, str]:
        """``{short name: camera key}`` for keys under ``observation.images.`` whose short name is unique."""
        short = [c[len(CAMERA_PREFIX) :] for c in self.cameras if c.startswith(CAMERA_PREFIX)]
        return {
            name: CAMERA_PREFIX + name
            for name in short
            if short.count(name) == 1 and name and name not in self.cameras
        }

    def metadata(self) -> dict[str, Any]:
        """The msgpack-able dict sent to every client right after it connects."""
        return {
            "protocol": PROTOCOL,
            "protocol_version": PROTOCOL_VERSION,
            "run": self.run,
            "method": self.method,
            "checkpoint": self.checkpoint,
            "checkpoint_step": self.step,
            "action_horizon": self.action_horizon,
            "action_dim": self.action_dim,
            "state_dim": self.state_dim,
            "cameras": list(self.cameras),
            "camera_aliases": self.camera_aliases(),
            "image_size": list(self.image_size),
            "needs_demo": self.needs_demo,
            "demo_mode": self.demo_mode,
            "demo_num_frames": self.demo_num_frames,
            "demo_image_size": self.demo_image_size,
            "demo_camera": self.demo_camera,
            "demo_cameras": dict(self.demo_cameras),
            "max_batch": self.max_batch,
        }
