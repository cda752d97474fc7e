"""Validation of client requests: from decoded msgpack dicts to typed requests, or a :class:`ProtocolError`.

Every check names the field and what was expected; a rejected request changes nothing on the server.
Camera images are fitted to the training size here (:func:`framework.serving.frames.fit_image`); demo
videos are only checked here and sampled in the model thread
(:attr:`framework.serving.spec.ServingSpec.demo_processor`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from framework.core.errors import did_you_mean
from framework.serving.frames import fit_image
from framework.serving.spec import ProtocolError, ServingSpec

STEP_KEYS = ("images", "state", "executed")
RESET_KEYS = ("reset", "prompt", "task", "demo", "episode_length", "seed", *STEP_KEYS)
_MAX_SEED = 2**63 - 1


@dataclass
class Observation:
    """One observation of a step.

    Attributes:
        images: ``(V, 3, H, W)`` uint8 camera views in training order, at the training size.
        state: ``(S,)`` float32 raw state.
        executed: Actions of the answered chunk the client executes before its next request (None: H).
    """

    images: np.ndarray
    state: np.ndarray
    executed: int | None


@dataclass
class ResetRequest:
    """Start a new episode on this connection.

    Attributes:
        prompt: The language instruction.
        demo: ``(T, H, W, 3)`` uint8 demonstration video as sent, or the view of the task's demo camera
            when several were sent (None: the method uses none).
        episode_length: Expected robot episode length in steps (None: unknown).
        seed: Seed of the episode's sampling noise (None: the server's base seed plus episodes started).
        observation: The first observation, answered with actions (None: answered with reset info).
        demo_ignored: A demo was sent to a method that uses none.
        task: The task name the client gave (None: none; picks the demo view with the prompt).
        demo_camera: The view picked from a multi-view demo (None: one video was sent).
    """

    prompt: str
    demo: np.ndarray | None
    episode_length: int | None
    seed: int | None
    observation: Observation | None
    demo_ignored: bool = False
    task: str | None = None
    demo_camera: str | None = None


@dataclass
class StepRequest:
    """Plan one chunk for the current episode's next observation."""

    observation: Observation


def _describe(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"an array of dtype {value.dtype} and shape {value.shape}"
    return "None" if value is None else f"a value of type {type(value).__name__}"


def _integer(value: Any, field: str, low: int, high: int) -> int:
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise ProtocolError(field, f"expected an integer in [{low}, {high}], got {_describe(value)}")
    if not low <= int(value) <= high:
        raise ProtocolError(field, f"expected an integer in [{low}, {high}], got {int(value)}")
    return int(value)


def _check_keys(message: dict, allowed: tuple[str, ...], what: str) -> None:
    for key in message:
        if not isinstance(key, str):
            raise ProtocolError("", f"request keys must be strings, got {key!r}")
        if key not in allowed:
            hint = did_you_mean(key, allowed)
            if key in RESET_KEYS:
                hint = " (only allowed together with 'reset': True)"
            raise ProtocolError(key, f"unknown key in a {what} request{hint}; allowed: {', '.join(allowed)}")


def _parse_images(value: Any, spec: ServingSpec) -> np.ndarray:
    if not isinstance(value, dict):
        expected = "a dict camera name -> (H, W, 3) uint8 image"
        raise ProtocolError("images", f"expected {expected}, got {_describe(value)}")
    aliases = spec.camera_aliases()
    views: dict[str, np.ndarray] = {}
    for name, image in value.items():
        key = aliases.get(name, name)
        if key not in spec.cameras:
            names = [*spec.cameras, *aliases]
            raise ProtocolError(
                f"images[{name!r}]",
                f"unknown camera{did_you_mean(str(name), names)}; cameras: {', '.join(spec.cameras)}",
            )
        if key in views:
            raise ProtocolError(f"images[{name!r}]", f"camera {key!r} given twice (full and short name)")
        views[key] = fit_image(image, spec.image_size, f"images[{name!r}]")
    missing = [c for c in spec.cameras if c not in views]
    if missing:
        raise ProtocolError("images", f"missing camera(s) {missing}; every camera of {list(spec.cameras)}")
    return np.stack([views[c] for c in spec.cameras])


def _parse_state(value: Any, spec: ServingSpec) -> np.ndarray:
    expected = f"a float array of shape ({spec.state_dim},)"
    if isinstance(value, list | tuple) and all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in value
    ):
        value = np.asarray(value, dtype=np.float64)
    if not isinstance(value, np.ndarray) or value.dtype.kind != "f":
        raise ProtocolError("state", f"expected {expected}, got {_describe(value)}")
    if value.shape != (spec.state_dim,):
        raise ProtocolError("state", f"expected {expected}, got shape {value.shape}")
    if not np.isfinite(value).all():
        raise ProtocolError("state", "contains NaN or infinite values")
    return value.astype(np.float32)


def _parse_observation(message: dict, spec: ServingSpec) -> Observation:
    for key in ("images", "state"):
        if key not in message:
            raise ProtocolError(key, "missing (a step needs 'images' and 'state')")
    executed = message.get("executed")
    if executed is not None:
        executed = _integer(executed, "executed", 0, spec.action_horizon)
    return Observation(_parse_images(message["images"], spec), _parse_state(message["state"], spec), executed)


def _parse_demo(value: Any, spec: ServingSpec, field: str = "demo") -> np.ndarray:
    expected = "a (T, H, W, 3) uint8 video with T >= 1"
    if not isinstance(value, np.ndarray):
        raise ProtocolError(field, f"expected {expected}, got {_describe(value)}")
    if value.dtype != np.uint8:
        raise ProtocolError(field, f"expected {expected}, got dtype {value.dtype}")
    if value.ndim != 4 or value.shape[-1] != 3 or min(value.shape) < 1:
        hint = " (channels first? send (T, H, W, 3))" if value.ndim == 4 and value.shape[1] == 3 else ""
        raise ProtocolError(field, f"expected {expected}, got shape {value.shape}{hint}")
    return value


def _pick_view(views: dict, task: str | None, prompt: str, spec: ServingSpec) -> tuple[Any, str]:
    """The view of a multi-view demo (``{camera: video}``) that training read for this task."""
    camera = spec.demo_camera_for(task, prompt)
    if camera is None:
        raise ProtocolError(
            "demo", "this run records no demo camera: send one (T, H, W, 3) video instead of a dict of views"
        )
    if camera not in views:
        sent = ", ".join(map(str, views)) or "none"
        raise ProtocolError(
            "demo",
            f"no view {camera!r}, the demo camera of task {task or prompt!r} (data.demo_cameras, else the "
            f"default {spec.demo_camera!r}); views sent: {sent}",
        )
    return views[camera], camera


def parse_reset(message: dict, spec: ServingSpec) -> ResetRequest:
    """A reset request (``"reset": True``), validated against ``spec``.

    ``demo`` is one video, or ``{camera key: video}``: then the server keeps the view of the task's demo
    camera (:meth:`ServingSpec.demo_camera_for` of ``task`` and ``prompt``), as training read it.
    """
    _check_keys(message, RESET_KEYS, "reset")
    prompt = message.get("prompt")
    if not isinstance(prompt, str) or not prompt.strip():
        raise ProtocolError("prompt", f"expected a non-empty instruction string, got {_describe(prompt)}")
    task = message.get("task")
    if task is not None and (not isinstance(task, str) or not task.strip()):
        raise ProtocolError("task", f"expected a non-empty task name string, got {_describe(task)}")
    demo, ignored, camera = message.get("demo"), False, None
    if isinstance(demo, dict) and spec.needs_demo:
        demo, camera = _pick_view(demo, task, prompt, spec)
    if isinstance(demo, dict):
        demo = next(iter(demo.values()), None)  # a method without a demo: only noted as ignored below
        if demo is None:
            raise ProtocolError("demo", "expected a (T, H, W, 3) uint8 video or {camera: video}, got {}")
    if demo is not None:
        demo = _parse_demo(demo, spec, "demo" if camera is None else f"demo[{camera!r}]")
        if not spec.needs_demo:
            demo, ignored = None, True
    elif spec.needs_demo:
        raise ProtocolError("demo", f"missing: method {spec.method!r} needs a (T, H, W, 3) uint8 demo video")
    length = message.get("episode_length")
    length = None if length is None else _integer(length, "episode_length", 1, 2**31 - 1)
    seed = message.get("seed")
    seed = None if seed is None else _integer(seed, "seed", 0, _MAX_SEED)
    observation = None
    if any(k in message for k in STEP_KEYS):
        observation = _parse_observation(message, spec)
    return ResetRequest(prompt, demo, length, seed, observation, ignored, task, camera)


def parse_request(message: Any, spec: ServingSpec) -> ResetRequest | StepRequest:
    """Validate one decoded request.

    Args:
        message: The decoded msgpack value of one client message.
        spec: The served policy's contract.

    Returns:
        A :class:`ResetRequest` (``"reset": True``) or a :class:`StepRequest`.

    Raises:
        ProtocolError: The request is malformed; the message says which field and what was expected.
    """
    if not isinstance(message, dict):
        raise ProtocolError("", f"expected a msgpack map (dict) request, got {_describe(message)}")
    reset = message.get("reset", False)
    if not isinstance(reset, bool | np.bool_):
        raise ProtocolError("reset", f"expected True or False, got {_describe(reset)}")
    if reset:
        return parse_reset(message, spec)
    _check_keys(message, ("reset", *STEP_KEYS), "step")
    return StepRequest(_parse_observation(message, spec))
