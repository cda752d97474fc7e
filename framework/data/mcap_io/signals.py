"""Values out of decoded messages: numbers along a :class:`SignalMap`, RGB frames out of image messages.

Messages are plain values (:func:`framework.data.mcap_io.messages.iter_messages`), so one code path serves
JSON and ROS 2 messages. Errors name the topic, the field and what was expected; the caller adds the file.
"""

from __future__ import annotations

import base64
from collections.abc import Mapping
from typing import Any

import numpy as np

from framework.data.mcap_io.mapping import SignalMap

_AXES = ("x", "y", "z", "w")  # order of a flattened {x, y, z[, w]} mapping


class SignalError(ValueError):
    """A message does not hold what the map file says (the message names topic and field)."""


def get_path(message: Any, path: str, topic: str) -> Any:
    """``message`` at a dotted ``path`` (integer parts index lists).

    Raises:
        SignalError: A part is missing (lists the keys that exist there).
    """
    value = message
    for part in path.split("."):
        if isinstance(value, Mapping) and part in value:
            value = value[part]
        elif isinstance(value, list) and part.lstrip("-").isdigit() and -len(value) <= int(part) < len(value):
            value = value[int(part)]
        else:
            have = ", ".join(map(str, value)) if isinstance(value, Mapping) else type(value).__name__
            raise SignalError(f"topic {topic!r}: field {path!r}: no {part!r} (there: {have})")
    return value


def flatten(value: Any, topic: str, path: str) -> list[float]:
    """A number, a list of numbers or an ``{x, y, z[, w]}`` mapping as a flat list of floats."""
    if isinstance(value, bool | int | float):
        return [float(value)]
    if isinstance(value, Mapping) and value and set(value) <= set(_AXES):
        return [float(value[a]) for a in _AXES if a in value]
    if isinstance(value, list) and all(isinstance(v, bool | int | float) for v in value):
        return [float(v) for v in value]
    raise SignalError(
        f"topic {topic!r}: field {path!r}: expected a number, a list of numbers or an {{x, y, z[, w]}} "
        f"mapping, got {type(value).__name__}"
    )


def field_names(signal: SignalMap, value: Any) -> list[str]:
    """Default feature names of a non-joint signal's values (``pose.position`` -> ``pose.position.x``...)."""
    path = signal.resolved_field()
    if isinstance(value, Mapping):
        return [f"{path}.{a}" for a in _AXES if a in value]
    if isinstance(value, list):
        return [f"{path}.{i}" for i in range(len(value))]
    return [path]


def joint_values(message: Any, signal: SignalMap, topic: str) -> dict[str, float]:
    """``{joint: value}`` for the wanted joints this message carries (JointState or foxglove.JointStates)."""
    field = signal.resolved_field()
    wanted = set(signal.joints or ())
    out: dict[str, float] = {}
    if isinstance(message, Mapping) and isinstance(message.get("joints"), list):  # foxglove.JointStates
        for joint in message["joints"]:
            if isinstance(joint, Mapping) and joint.get("name") in wanted and joint.get(field) is not None:
                out[joint["name"]] = float(joint[field])
        return out
    names = get_path(message, "name", topic)
    values = get_path(message, field, topic)
    if not isinstance(names, list) or not isinstance(values, list):
        raise SignalError(f"topic {topic!r}: expected a JointState (lists `name` and `{field}`)")
    if values and len(values) != len(names):
        raise SignalError(f"topic {topic!r}: {len(names)} joint names but {len(values)} `{field}` values")
    for name, value in zip(names, values, strict=False):
        if name in wanted:
            out[name] = float(value)
    return out


def joint_names_in(message: Any) -> list[str]:
    """The joint names a JointState-like message carries (for error messages)."""
    if isinstance(message, Mapping) and isinstance(message.get("joints"), list):
        return [str(j.get("name")) for j in message["joints"] if isinstance(j, Mapping)]
    names = message.get("name") if isinstance(message, Mapping) else None
    return [str(n) for n in names] if isinstance(names, list) else []


def transform_value(message: Any, signal: SignalMap, topic: str) -> Any | None:
    """The field of the transform to ``signal.child_frame`` in a TF message (None: not in this message)."""
    items = message.get("transforms") if isinstance(message, Mapping) else None
    for item in items if isinstance(items, list) else [message]:
        if isinstance(item, Mapping) and item.get("child_frame_id") == signal.child_frame:
            body = item.get("transform", item)  # ROS TransformStamped nests it; foxglove does not
            return get_path(body, signal.resolved_field(), topic)
    return None


def _raw_bytes(data: Any) -> bytes:
    """Image payload: bytes (cdr), a base64 string (JSON) or a list of ints."""
    if isinstance(data, bytes | bytearray | memoryview):
        return bytes(data)
    if isinstance(data, str):
        return base64.b64decode(data)
    if isinstance(data, list):
        return bytes(data)
    raise SignalError(f"image data: expected bytes or a base64 string, got {type(data).__name__}")


def decode_image(message: Any, topic: str) -> np.ndarray:
    """An RGB frame ``(H, W, 3)`` uint8 from a compressed (``format`` + ``data``) or raw image message.

    Compressed: ``foxglove.CompressedImage`` / ``sensor_msgs/msg/CompressedImage`` (JPEG, PNG, WebP: any
    format OpenCV reads). Raw: ``sensor_msgs/msg/Image`` / ``foxglove.RawImage`` with encoding rgb8,
    bgr8, rgba8, bgra8 or mono8.
    """
    import cv2

    if not isinstance(message, Mapping) or "data" not in message:
        raise SignalError(f"topic {topic!r}: expected an image message with `data`")
    data = _raw_bytes(message["data"])
    if "encoding" in message and "width" in message:  # raw
        encoding, width, height = (
            str(message["encoding"]).lower(),
            int(message["width"]),
            int(message["height"]),
        )
        channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}.get(encoding)
        if channels is None:
            raise SignalError(
                f"topic {topic!r}: raw image encoding {encoding!r} is not supported "
                "(expected rgb8, bgr8, rgba8, bgra8 or mono8)"
            )
        step = int(message.get("step") or width * channels)
        if len(data) < step * height or step < width * channels:
            raise SignalError(
                f"topic {topic!r}: {len(data)} data bytes for a {width}x{height} {encoding} image"
            )
        rows = np.frombuffer(data, np.uint8)[: step * height].reshape(height, step)
        pixels = rows[:, : width * channels].reshape(height, width, channels)
        if channels == 1:
            return np.repeat(pixels, 3, axis=2)
        rgb = pixels[..., :3]
        return np.ascontiguousarray(rgb[..., ::-1] if encoding.startswith("bgr") else rgb)
    decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if decoded is None:
        fmt = message.get("format", "?")
        raise SignalError(f"topic {topic!r}: cannot decode a compressed image (format {fmt!r})")
    return np.ascontiguousarray(decoded[..., ::-1])
