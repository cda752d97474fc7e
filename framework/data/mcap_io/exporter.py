"""A dataset episode (and a run's predicted traces) -> one MCAP file for Foxglove (`dcvla data export-mcap`).

Topics (JSON encoding, Foxglove well-known schemas, see :mod:`framework.data.mcap_io.schemas`):

- ``/camera/<short>``: ``foxglove.CompressedImage``, JPEG, one per frame and camera;
- ``/camera/<short>/annotations``: ``foxglove.ImageAnnotations`` of static cameras with traces: the
  dataset's trace labels of frame t (its future end-effector points ``t + 5 .. t + 25``, green) and, for a
  run directory whose method predicts traces, the predicted trace of frame t (red); pixel coordinates
  ``x = u W``, ``y = v H`` (origin at the image's top-left corner, as Foxglove draws them);
- ``/eef/pose``: ``foxglove.PoseInFrame`` per frame and ``/eef/trajectory``: ``foxglove.PosesInFrame``
  (the whole path, once at the first frame), in frame ``world``, when the dataset has
  ``observation.eef_pos`` (orientation: identity, none is stored);
- ``/state`` and ``/action``: ``dcvla.Vector`` (``values`` and ``names``) per frame;
- metadata ``episode``: dataset, episode, task, fps (and run, checkpoint step).

Frame t is logged at ``start + round(t * 1e9 / fps)`` ns, ``start`` being the recording's start time for a
dataset imported from MCAP (``meta/mcap.json``), else 0. The file is written to a temporary sibling and
renamed into place.
"""

from __future__ import annotations

import base64
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from framework.core.atomic import atomic_write_file
from framework.core.errors import DatasetError, InvalidInputError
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


class _Source:
    """What to export: a dataset episode and, for a run directory, the run's policy."""

    def __init__(self, path: Path, episode: int) -> None:
        from framework.data.lerobot_v3 import LeRobotV3Dataset

        self.run_dir: Path | None = None
        self.config: Any = None
        if (path / "config.yaml").is_file():
            from framework.config.loader import load_experiment

            self.run_dir = path
            (run,) = load_experiment(path / "config.yaml")
            self.config = run.config
            root = Path(run.config.data.dataset)
        elif (path / "meta" / "info.json").is_file():
            root = path
        else:
            raise InvalidInputError(
                f"{path}: neither a run directory (config.yaml) nor a LeRobot v3.0 dataset (meta/info.json)"
            )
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
        fps = self.dataset.fps
        return [self.start_ns + round(t * 1_000_000_000 / fps) for t in range(self.length)]


def _demo_frames(source: _Source, policy: Any) -> tuple[Any, bool]:
    """The demo the method trained with for this episode: (frames or None, whether traces can be asked)."""
    from framework.data.lerobot_v3 import LeRobotV3Dataset
    from framework.data.samples import _uniform_frames, load_pairing

    requirements = policy.policy.method.data_requirements()
    if requirements.demo is None:
        return None, requirements.demo_pair is None  # demo-pair methods (UniSkill) predict no traces
    data = source.config.data
    demo = LeRobotV3Dataset(data.demo_dataset) if data.demo_dataset else source.dataset
    episode = source.episode
    if data.demo_dataset:  # as training: a demo dataset is paired through its meta/pairing.json
        pairing = load_pairing(demo, source.dataset)
        if episode not in pairing:
            raise DatasetError(demo.root / "meta" / "pairing.json", f"robot episode {episode} has no demo")
        episode = pairing[episode]
    camera = requirements.demo.camera or demo.camera_keys[0]
    frames = _uniform_frames(
        demo, camera, episode, requirements.demo.num_frames, requirements.demo.image_size
    )
    return frames, True


def predict_traces(source: _Source, device: str, every: int) -> dict[str, np.ndarray]:
    """The run's predicted traces of every frame: ``{camera short name: (T, N, 2)}`` (NaN: not visible).

    The policy sees frame t's cameras and state (open loop over the recorded episode); with ``every`` > 1
    it predicts at frames 0, every, 2 every, ... and each prediction is held until the next one. Empty
    when the method predicts no 2-D traces.
    """
    from framework.inference import BatchedPolicy

    policy = BatchedPolicy.from_run(source.run_dir, device=device)
    demo, can = _demo_frames(source, policy)
    if not can:
        return {}
    cams = list(policy.meta["cameras"])
    ds, ep = source.dataset, source.episode
    frames = np.stack([ds.read_frames(c, ep, np.arange(source.length)) for c in cams], axis=1)
    states = ds.read_columns(ep, [policy.state_key])[policy.state_key]
    session = policy.start(source.task, demo_frames=demo, episode_length=source.length)
    out: dict[str, np.ndarray] = {}
    for t in range(0, source.length, every):
        images = frames[t].transpose(0, 3, 1, 2)[None]
        _, traces = policy.predict([session], images, states[t][None], executed=[every], return_traces=True)
        if traces[0] is None:
            return {}
        for cam, points in traces[0].items():
            held = out.setdefault(cam, np.full((source.length, *points.shape), np.nan, np.float32))
            held[t : t + every] = points
    return out


def export_mcap(
    path: str | Path,
    out: str | Path,
    episode: int = 0,
    device: str = "cpu",
    trace_every: int = 1,
    jpeg_quality: int = 90,
) -> dict[str, Any]:
    """Export one episode of a dataset or of a run's dataset to an MCAP file (topics: module docstring).

    Args:
        path: A LeRobot v3.0 dataset or a run directory (its ``config.yaml`` names the dataset).
        out: The ``.mcap`` file to write (replaced atomically).
        episode: Episode index.
        device: Where a run's policy predicts traces.
        trace_every: Predict traces every this many frames (run directories).
        jpeg_quality: JPEG quality of the camera frames (1-100).

    Returns:
        ``{"out", "messages": {topic: count}, "predicted_traces": bool}``.
    """
    if trace_every < 1:
        raise InvalidInputError(f"--trace-every must be >= 1, got {trace_every}")
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import Writer

    source = _Source(Path(path), episode)
    ds, ep, times = source.dataset, source.episode, source.times()
    frames = np.arange(source.length)
    predicted = predict_traces(source, device, trace_every) if source.run_dir is not None else {}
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
            if source.run_dir is not None:
                meta["run"] = str(source.run_dir)
            writer.add_metadata("episode", meta)
            writer.finish()

    out = Path(out)
    atomic_write_file(out, write)
    log.info("wrote %s: %s", out, ", ".join(f"{t} ({n})" for t, n in sorted(counts.items())))
    return {"out": str(out), "messages": counts, "predicted_traces": bool(predicted)}
