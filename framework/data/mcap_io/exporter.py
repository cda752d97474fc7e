"""A dataset episode (and traces predicted for it) -> one MCAP file for Foxglove (`dcvla data export-mcap`).

Topics (JSON encoding, Foxglove well-known schemas, see :mod:`framework.data.mcap_io.schemas`):

- ``/camera/<short>``: ``foxglove.CompressedImage``, JPEG, one per frame and camera;
- ``/camera/<short>/annotations``: ``foxglove.ImageAnnotations`` of static cameras with traces: the
  dataset's trace labels of frame t (its future end-effector points ``t + 5 .. t + 25``, green) and, when
  given (a run's policy, :mod:`framework.results.run_mcap`), the predicted trace of frame t (red); pixel
  coordinates ``x = u W``, ``y = v H`` (origin at the image's top-left corner, as Foxglove draws them);
- ``/eef/pose``: ``foxglove.PoseInFrame`` per frame and ``/eef/trajectory``: ``foxglove.PosesInFrame``
  (the whole path, once at the first frame), in frame ``world``, when the dataset has
  ``observation.eef_pos`` (orientation: identity, none is stored);
- ``/state`` and ``/action``: ``dcvla.Vector`` (``values`` and ``names``) per frame;
- metadata ``episode``: dataset, episode, task, fps (plus what the caller adds, e.g. the run).

Frame t is logged at ``start + round(t * 1e9 / fps)`` ns, ``start`` being the recording's start time for a
dataset imported from MCAP (``meta/mcap.json``), else 0. The file is written to a temporary sibling and
renamed into place.
"""

from __future__ import annotations

import base64
import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from framework.core.atomic import atomic_write_file
from framework.core.errors import DatasetError
from framework.data.mcap_io.schemas import (
    COMPRESSED_IMAGE,
    IMAGE_ANNOTATIONS,
    LINE_STRIP,
    POINTS,
    POSE_IN_FRAME,
    POSES_IN_FRAME,
    VECTOR,
    stamp,
)
from framework.data.traces import EEF_POS_KEY, camera_short_name, future_indices, trace_key, trace_valid_key

log = logging.getLogger(__name__)

LABEL_COLOR = {"r": 0.1, "g": 0.9, "b": 0.2, "a": 1.0}  # dataset trace labels
PREDICTED_COLOR = {"r": 1.0, "g": 0.15, "b": 0.1, "a": 1.0}  # the policy's predicted traces
IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def _jpeg(image: np.ndarray, quality: int) -> str:
    """RGB (H, W, 3) uint8 -> base64 JPEG."""
    import cv2

    ok, data = cv2.imencode(
        ".jpg", np.ascontiguousarray(image[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:
        raise RuntimeError("OpenCV could not encode a JPEG frame")
    return base64.b64encode(data.tobytes()).decode("ascii")


def _annotation(ns: int, uv: np.ndarray, width: int, height: int, color: dict) -> list[dict]:
    """A line strip and its points for ``uv`` (N, 2) in [0, 1] (NaN rows: not visible, skipped)."""
    keep = np.isfinite(uv).all(axis=1)
    points = [{"x": float(u * width), "y": float(v * height)} for u, v in uv[keep]]
    if not points:
        return []
    base = {"timestamp": stamp(ns), "points": points, "outline_color": color, "outline_colors": []}
    return [
        {**base, "type": LINE_STRIP, "thickness": 2.0, "fill_color": color},
        {**base, "type": POINTS, "thickness": 5.0, "fill_color": color},
    ]


class EpisodeSource:
    """One episode of a LeRobot v3.0 dataset and its clock.

    Args:
        root: The dataset root.
        episode: Episode index.

    Raises:
        DatasetError: The dataset has no such episode.
    """

    def __init__(self, root: Path, episode: int) -> None:
        from framework.data.lerobot_v3 import LeRobotV3Dataset

        self.dataset = LeRobotV3Dataset(root)
        if not 0 <= episode < self.dataset.num_episodes:
            raise DatasetError(root, f"no episode {episode} (the dataset has {self.dataset.num_episodes})")
        self.episode = episode
        self.length = self.dataset.episode(episode).length
        self.task = self.dataset.episode(episode).tasks[0] if self.dataset.episode(episode).tasks else ""
        sources = self.dataset.read_meta_json("mcap.json")
        try:
            self.start_ns = int(sources["episodes"][episode]["start_time_ns"])
        except (TypeError, KeyError, IndexError, ValueError):
            self.start_ns = 0

    def times(self) -> list[int]:
        """Log time (ns) of every frame."""
        fps = self.dataset.fps
        return [self.start_ns + round(t * 1_000_000_000 / fps) for t in range(self.length)]


def export_mcap(
    source: EpisodeSource,
    out: str | Path,
    predicted: Mapping[str, np.ndarray] | None = None,
    metadata: Mapping[str, str] | None = None,
    jpeg_quality: int = 90,
) -> dict[str, Any]:
    """Export one dataset episode to an MCAP file (topics: module docstring).

    Args:
        source: The episode.
        out: The ``.mcap`` file to write (replaced atomically).
        predicted: Predicted traces to draw, ``{camera short name: (T, N, 2)}`` normalized ``(u, v)``
            (NaN: not visible), e.g. a run's policy's (:mod:`framework.results.run_mcap`).
        metadata: Entries added to the ``episode`` metadata record.
        jpeg_quality: JPEG quality of the camera frames (1-100).

    Returns:
        ``{"out", "messages": {topic: count}, "predicted_traces": bool}``.
    """
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import Writer

    ds, ep, times = source.dataset, source.episode, source.times()
    frames = np.arange(source.length)
    predicted = dict(predicted or {})
    numeric = [k for k in ("observation.state", "action", EEF_POS_KEY) if k in ds.features]
    labels = [c for c in ds.camera_keys if trace_key(c) in ds.features and trace_valid_key(c) in ds.features]
    columns = ds.read_columns(
        ep, numeric + [trace_key(c) for c in labels] + [trace_valid_key(c) for c in labels]
    )
    counts: dict[str, int] = {}

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            writer = Writer(handle)
            writer.start(profile="", library="dcvla")
            ids = {
                s["title"]: writer.register_schema(
                    s["title"], SchemaEncoding.JSONSchema, json.dumps(s).encode()
                )
                for s in (COMPRESSED_IMAGE, IMAGE_ANNOTATIONS, POSE_IN_FRAME, POSES_IN_FRAME, VECTOR)
            }
            channels: dict[str, int] = {}

            def emit(topic: str, schema: str, ns: int, message: dict) -> None:
                if topic not in channels:
                    channels[topic] = writer.register_channel(topic, MessageEncoding.JSON, ids[schema])
                writer.add_message(channels[topic], ns, json.dumps(message).encode(), ns)
                counts[topic] = counts.get(topic, 0) + 1

            for cam in ds.camera_keys:
                short = camera_short_name(cam)
                images = ds.read_frames(cam, ep, frames)
                height, width = images.shape[1:3]
                for t, ns in enumerate(times):
                    data = _jpeg(images[t], jpeg_quality)
                    emit(f"/camera/{short}", "foxglove.CompressedImage", ns, {
                        "timestamp": stamp(ns), "frame_id": short, "data": data, "format": "jpeg",
                    })  # fmt: skip
                    marks = []
                    if cam in labels:
                        future = future_indices(t, source.length)
                        uv = columns[trace_key(cam)][future].astype(np.float32)
                        uv[columns[trace_valid_key(cam)][future].reshape(-1) < 0.5] = np.nan
                        marks += _annotation(ns, uv, width, height, LABEL_COLOR)
                    if short in predicted:
                        marks += _annotation(ns, predicted[short][t], width, height, PREDICTED_COLOR)
                    if cam in labels or short in predicted:
                        emit(f"/camera/{short}/annotations", "foxglove.ImageAnnotations", ns, {
                            "circles": [], "points": marks, "texts": [],
                        })  # fmt: skip
            if EEF_POS_KEY in columns:
                poses = [
                    {"position": dict(zip("xyz", map(float, p), strict=True)), "orientation": IDENTITY}
                    for p in columns[EEF_POS_KEY]
                ]
                emit("/eef/trajectory", "foxglove.PosesInFrame", times[0], {
                    "timestamp": stamp(times[0]), "frame_id": "world", "poses": poses,
                })  # fmt: skip
                for ns, pose in zip(times, poses, strict=True):
                    emit("/eef/pose", "foxglove.PoseInFrame", ns, {
                        "timestamp": stamp(ns), "frame_id": "world", "pose": pose,
                    })  # fmt: skip
            for key, topic in (("observation.state", "/state"), ("action", "/action")):
                if key not in columns:
                    continue
                names = ds.features[key].get("names") or []
                names = [str(n) for n in names] if isinstance(names, list) else []
                for ns, row in zip(times, columns[key].reshape(source.length, -1), strict=True):
                    emit(topic, "dcvla.Vector", ns, {
                        "timestamp": stamp(ns), "values": [float(v) for v in row], "names": names,
                    })  # fmt: skip
            meta = {"dataset": str(ds.root), "episode": str(ep), "task": source.task, "fps": str(ds.fps)}
            writer.add_metadata("episode", {**meta, **(metadata or {})})
            writer.finish()

    out = Path(out)
    atomic_write_file(out, write)
    log.info("wrote %s: %s", out, ", ".join(f"{t} ({n})" for t, n in sorted(counts.items())))
    return {"out": str(out), "messages": counts, "predicted_traces": bool(predicted)}
