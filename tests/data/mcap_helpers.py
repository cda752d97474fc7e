"""MCAP recordings written by the tests: a JSON-schema file (Foxglove) and a ROS 2 cdr file.

Every value identifies the message it came from, so the tests can check the resampling rule value by value:
camera frame i is a solid colour ``colour(i)``, joint ``j`` of message i is ``i + offset_j``, the eef
position of message i is ``(0.01 i, 0.1, 0.5)``.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import cv2
import numpy as np

BASE_NS = 1_700_000_000 * 1_000_000_000  # recording start (an absolute time, as robots log)
MS = 1_000_000
SIZE = 32  # image side, pixels
JOINT_OFFSETS = {"j1": 0.0, "j2": 0.5, "finger": 1000.0}  # value of joint j in message i: i + offset


def times(start_ms: float, hz: float, count: int) -> list[int]:
    """Log times (ns) of a stream."""
    return [BASE_NS + round(start_ms * MS + i * 1e9 / hz) for i in range(count)]


def colour(i: int) -> np.ndarray:
    """The RGB frame of camera message i, (SIZE, SIZE, 3) uint8."""
    frame = np.zeros((SIZE, SIZE, 3), np.uint8)
    frame[..., 0], frame[..., 1], frame[..., 2] = (20 * i) % 256, 255 - (7 * i) % 256, 100
    frame[: SIZE // 2, : SIZE // 2, 2] = 200  # a quadrant, so a flipped image is caught
    return frame


def png(frame: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", frame[..., ::-1])
    assert ok
    return data.tobytes()


def held(stream: list[int], tick: int) -> int:
    """Index of the latest message at or before ``tick`` (the rule, written out plainly)."""
    return max(i for i, t in enumerate(stream) if t <= tick)


# Stream layout shared by both files (start ms, Hz, count).
CAMERA = (50.0, 15.0, 15)  # t0 of the episode (the latest first message)
JOINTS = (0.0, 50.0, 60)
EEF = (20.0, 20.0, 24)


def _json_schema(title: str, properties: dict) -> bytes:
    return json.dumps({"title": title, "type": "object", "properties": properties}).encode()


def write_json_mcap(path: Path, offset: int = 0, extra_topics: bool = True) -> None:
    """foxglove.CompressedImage (PNG) + foxglove.JointStates + foxglove.PoseInFrame, JSON-encoded."""
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import Writer

    with open(path, "wb") as handle:
        w = Writer(handle)
        w.start(profile="", library="dcvla-tests")
        img = w.register_schema(
            "foxglove.CompressedImage", SchemaEncoding.JSONSchema, _json_schema("img", {})
        )
        js = w.register_schema("foxglove.JointStates", SchemaEncoding.JSONSchema, _json_schema("js", {}))
        pose = w.register_schema("foxglove.PoseInFrame", SchemaEncoding.JSONSchema, _json_schema("pose", {}))
        cam_ch = w.register_channel("/camera/front", MessageEncoding.JSON, img)
        js_ch = w.register_channel("/joint_states", MessageEncoding.JSON, js)
        eef_ch = w.register_channel("/eef_pose", MessageEncoding.JSON, pose)
        if extra_topics:
            w.register_channel("/diagnostics", MessageEncoding.JSON, js)
        messages = []
        for i, t in enumerate(times(*CAMERA)):
            data = base64.b64encode(png(colour(i + offset))).decode()
            msg = {"timestamp": {"sec": t // 10**9, "nsec": t % 10**9}, "frame_id": "front", "data": data}
            messages.append((t, cam_ch, {**msg, "format": "png"}))
        for i, t in enumerate(times(*JOINTS)):
            joints = [{"name": n, "position": i + off + offset} for n, off in JOINT_OFFSETS.items()]
            messages.append((t, js_ch, {"timestamp": {"sec": 0, "nsec": 0}, "joints": joints}))
        for i, t in enumerate(times(*EEF)):
            position = {"x": 0.01 * i, "y": 0.1, "z": 0.5}
            messages.append((t, eef_ch, {"frame_id": "world", "pose": {"position": position}}))
        for t, ch, msg in sorted(messages, key=lambda m: m[0]):
            w.add_message(ch, t, json.dumps(msg).encode(), t)
        w.finish()


_HEADER = """
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
IMAGE_DEF = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
IMAGE_DEF += "uint32 step\nuint8[] data" + _HEADER
COMPRESSED_DEF = "std_msgs/Header header\nstring format\nuint8[] data" + _HEADER
JOINT_DEF = "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort"
JOINT_DEF += _HEADER
TF_DEF = (
    """geometry_msgs/TransformStamped[] transforms
================================================================================
MSG: geometry_msgs/TransformStamped
std_msgs/Header header
string child_frame_id
geometry_msgs/Transform transform
================================================================================
MSG: geometry_msgs/Transform
geometry_msgs/Vector3 translation
geometry_msgs/Quaternion rotation
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w"""
    + _HEADER
)


def _header(t: int, frame: str = "") -> dict:
    return {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": frame}


def write_ros2_mcap(path: Path) -> None:
    """sensor_msgs Image (rgb8) + CompressedImage (PNG), JointState (arm and finger in separate messages)
    and tf2_msgs TFMessage (the eef transform among others), ROS 2 cdr."""
    from mcap_ros2.writer import Writer

    with open(path, "wb") as handle:
        w = Writer(handle)
        image = w.register_msgdef("sensor_msgs/msg/Image", IMAGE_DEF)
        compressed = w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED_DEF)
        joint = w.register_msgdef("sensor_msgs/msg/JointState", JOINT_DEF)
        tf = w.register_msgdef("tf2_msgs/msg/TFMessage", TF_DEF)
        messages = []
        for i, t in enumerate(times(*CAMERA)):
            frame = colour(i)
            raw = {"header": _header(t, "front"), "height": SIZE, "width": SIZE, "encoding": "rgb8"}
            raw.update(is_bigendian=0, step=SIZE * 3, data=frame.tobytes())
            messages.append((t, "/front/image_raw", image, raw))
            packed = {"header": _header(t, "wrist"), "format": "png", "data": png(colour(i + 3))}
            messages.append((t, "/wrist/image/compressed", compressed, packed))
        for i, t in enumerate(times(*JOINTS)):
            arm = {"header": _header(t), "name": ["j1", "j2"], "position": [i + 0.0, i + 0.5]}
            messages.append((t, "/joint_states", joint, {**arm, "velocity": [], "effort": []}))
            finger = {"header": _header(t), "name": ["finger"], "position": [i + 1000.0]}
            messages.append((t + 1, "/joint_states", joint, {**finger, "velocity": [], "effort": []}))
        for i, t in enumerate(times(*EEF)):
            rot = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
            other = {"header": _header(t, "world"), "child_frame_id": "base", "transform": {
                "translation": {"x": 9.0, "y": 9.0, "z": 9.0}, "rotation": rot}}  # fmt: skip
            eef = {"header": _header(t, "world"), "child_frame_id": "ee_link", "transform": {
                "translation": {"x": 0.01 * i, "y": 0.1, "z": 0.5}, "rotation": rot}}  # fmt: skip
            messages.append((t, "/tf", tf, {"transforms": [other, eef]}))
        for t, topic, schema, msg in sorted(messages, key=lambda m: m[0]):
            w.write_message(topic, schema, msg, log_time=t, publish_time=t)
        w.finish()
