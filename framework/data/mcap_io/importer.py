"""MCAP recordings -> a LeRobot v3.0 dataset (``dcvla data import-mcap``).

One MCAP file is one episode; a directory gives one episode per ``*.mcap`` file, in sorted name order.
Every mapped stream is resampled to the map's fps by the rule of :mod:`framework.data.mcap_io.resample`
(zero-order hold over the span in which every stream has data). Features:

- ``observation.images.<camera>`` uint8 (H, W, 3) per mapped camera (video, or PNG with
  ``use_videos: false``);
- ``observation.state`` float32 (S,): the ``state`` signals then the ``gripper``, concatenated in order;
- ``observation.eef_pos`` float32 (3,) when ``eef_pos`` is mapped, and, for every static camera with a
  calibration, the trace label columns of :mod:`framework.data.traces`;
- ``action`` float32 (A,): ``next_state`` (a_t = s_{t+1}, the last frame repeats its state) or the
  resampled ``command`` signals;
- demo-only maps (human demonstrations) write the cameras only.

``meta/cameras.json`` holds the calibration (the schema ``dcvla data add-traces`` reads), ``meta/mcap.json``
the source file and start time of each episode, and ``meta/pairing.json`` a demo-only map's pairing.
The dataset is written by :class:`framework.data.writer.LeRobotV3Writer` into a hidden sibling directory
and renamed into place at the end: an error leaves nothing at ``out``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from framework.core.errors import DatasetError, InvalidInputError
from framework.data.mcap_io.mapping import McapMap, SignalMap, load_map
from framework.data.mcap_io.messages import describe_topics, iter_messages, list_topics
from framework.data.mcap_io.resample import episode_ticks, hold_indices
from framework.data.mcap_io.signals import (
    SignalError,
    decode_image,
    field_names,
    flatten,
    get_path,
    joint_names_in,
    joint_values,
    transform_value,
)
from framework.data.traces import (
    EEF_POS_KEY,
    CameraCalibration,
    compute_traces,
    parse_camera,
    static_cameras,
    trace_features,
)

CAMERA_PREFIX = "observation.images."  # + camera name


@dataclass
class _Stream:
    """Messages of one stream: log times and values (numbers) or raw image messages."""

    label: str  # for messages: "topic /x, joint j"
    times: list[int] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)


@dataclass
class Episode:
    """One recording, resampled.

    Attributes:
        path: The MCAP file.
        task: Its instruction.
        frames: ``{feature: (T, ...)}``: cameras uint8 (T, H, W, 3), numeric float32 (T, D).
        names: ``{numeric feature: D names}``.
        recorded_sizes: ``{camera name: (height, width)}`` as recorded (before ``resize``).
        start_ns: Log time of frame 0.
    """

    path: Path
    task: str
    frames: dict[str, np.ndarray]
    names: dict[str, list[str]]
    recorded_sizes: dict[str, tuple[int, int]]
    start_ns: int


class _Signal:
    """The streams of one :class:`SignalMap` (one per joint, else one) and how to read a message."""

    def __init__(self, signal: SignalMap) -> None:
        self.signal = signal
        where = f"topic {signal.topic!r}"
        if signal.joints is not None:
            self.streams = {j: _Stream(f"{where}, joint {j!r}") for j in signal.joints}
        else:
            what = f"child_frame {signal.child_frame!r}, " if signal.child_frame else ""
            self.streams = {"": _Stream(f"{where}, {what}field {signal.resolved_field()!r}")}
        self.example: Any = None  # a raw field value (for default names)
        self.seen: set[str] = set()  # joint names / child frames seen (for errors)

    def add(self, log_time: int, message: Any) -> None:
        sig, topic = self.signal, self.signal.topic
        if sig.joints is not None:
            self.seen.update(joint_names_in(message))
            for joint, value in joint_values(message, sig, topic).items():
                self.streams[joint].times.append(log_time)
                self.streams[joint].values.append([value])
            return
        if sig.child_frame is not None:
            items = message.get("transforms") if isinstance(message, dict) else None
            for item in items if isinstance(items, list) else [message]:
                if isinstance(item, dict) and "child_frame_id" in item:
                    self.seen.add(str(item["child_frame_id"]))
            raw = transform_value(message, sig, topic)
            if raw is None:
                return
        else:
            raw = get_path(message, sig.resolved_field(), topic)
        stream = self.streams[""]
        values = flatten(raw, topic, sig.resolved_field())
        if stream.values and len(values) != len(stream.values[0]):
            raise SignalError(
                f"{stream.label}: {len(values)} values in one message, {len(stream.values[0])} in an "
                "earlier one"
            )
        self.example = raw if self.example is None else self.example
        stream.times.append(log_time)
        stream.values.append(values)

    def check(self) -> None:
        for stream in self.streams.values():
            if stream.times:
                continue
            if self.signal.joints is not None:
                raise SignalError(
                    f"{stream.label}: no message has this joint (joints seen: {', '.join(sorted(self.seen))})"
                )
            if self.signal.child_frame is not None:
                raise SignalError(
                    f"{stream.label}: no transform has this child frame "
                    f"(child frames seen: {', '.join(sorted(self.seen)) or 'none'})"
                )
            raise SignalError(f"{stream.label}: no messages")

    def names(self) -> list[str]:
        sig = self.signal
        names = sig.joints if sig.joints is not None else field_names(sig, self.example)
        if sig.names is not None:
            width = sum(len(s.values[0]) for s in self.streams.values())
            if len(sig.names) != width:
                raise SignalError(f"topic {sig.topic!r}: {len(sig.names)} names for {width} values")
            return list(sig.names)
        return list(names)


def _collect_files(source: Path) -> list[Path]:
    if source.is_dir():
        files = sorted(p for p in source.iterdir() if p.suffix == ".mcap" and p.is_file())
        if not files:
            raise DatasetError(source, "no *.mcap files in this directory")
        return files
    if not source.is_file():
        raise DatasetError(source, "no such MCAP file or directory")
    return [source]


def read_episode(path: Path, mapping: McapMap) -> Episode:
    """Read and resample one recording (see the module docstring for the features).

    Raises:
        DatasetError: A mapped topic is missing (the message lists the file's topics), a message does
            not hold the mapped field, image sizes change, or the streams do not overlap.
    """
    topics = list_topics(path)
    signals = {feature: [_Signal(s) for s in sigs] for feature, sigs in mapping.signals().items()}
    wanted = {cam.topic for cam in mapping.cameras.values()}
    wanted |= {s.signal.topic for sigs in signals.values() for s in sigs}
    missing = sorted(wanted - set(topics))
    if missing:
        raise DatasetError(
            path,
            f"mapped topic(s) {', '.join(missing)} not in the file; its topics: {describe_topics(topics)}",
        )
    cameras = {
        name: _Stream(f"camera {name!r}, topic {cam.topic!r}") for name, cam in mapping.cameras.items()
    }
    by_topic: dict[str, list[Any]] = {}
    for name, cam in mapping.cameras.items():
        by_topic.setdefault(cam.topic, []).append(cameras[name])
    for sigs in signals.values():
        for sig in sigs:
            by_topic.setdefault(sig.signal.topic, []).append(sig)
    try:
        for topic, _, log_time, message in iter_messages(path, wanted):
            for target in by_topic[topic]:
                if isinstance(target, _Stream):
                    target.times.append(log_time)
                    target.values.append(message)
                else:
                    target.add(log_time, message)
        for stream in cameras.values():
            if not stream.times:
                raise SignalError(f"{stream.label}: no messages")
        for sigs in signals.values():
            for sig in sigs:
                sig.check()
        return _resample(path, mapping, cameras, signals)
    except SignalError as exc:
        raise DatasetError(path, str(exc)) from None


def _resample(
    path: Path, mapping: McapMap, cameras: dict[str, _Stream], signals: dict[str, list[_Signal]]
) -> Episode:
    import cv2

    streams: dict[str, _Stream] = {s.label: s for s in cameras.values()}
    for sigs in signals.values():
        streams.update({s.label: s for sig in sigs for s in sig.streams.values()})
    times = {label: np.asarray(s.times, np.int64) for label, s in streams.items()}
    try:
        ticks = episode_ticks(times, mapping.fps)
    except ValueError as exc:
        raise DatasetError(path, str(exc)) from None
    frames: dict[str, np.ndarray] = {}
    names: dict[str, list[str]] = {}
    sizes: dict[str, tuple[int, int]] = {}
    for name, stream in cameras.items():
        held = hold_indices(times[stream.label], ticks)
        decoded = {
            int(i): decode_image(stream.values[int(i)], mapping.cameras[name].topic) for i in np.unique(held)
        }
        shapes = {img.shape for img in decoded.values()}
        if len(shapes) > 1:
            raise SignalError(
                f"{stream.label}: the image size changes within the recording: {sorted(shapes)}"
            )
        resize = mapping.cameras[name].resize
        if resize is not None:
            decoded = {
                i: cv2.resize(img, (resize[1], resize[0]), interpolation=cv2.INTER_AREA)
                for i, img in decoded.items()
            }
        sizes[name] = next(iter(shapes))[:2]
        frames[CAMERA_PREFIX + name] = np.stack([decoded[int(i)] for i in held])
    for feature, sigs in signals.items():
        columns = []
        for sig in sigs:
            for stream in sig.streams.values():
                values = np.asarray(stream.values, np.float64)
                columns.append(values[hold_indices(times[stream.label], ticks)])
        frames[feature] = np.concatenate(columns, axis=1).astype(np.float32)
        names[feature] = [n for sig in sigs for n in sig.names()]
    if EEF_POS_KEY in frames and frames[EEF_POS_KEY].shape[1] != 3:
        raise SignalError(
            f"eef_pos (topic {mapping.eef_pos.topic!r}): expected 3 values (x, y, z), "
            f"got {frames[EEF_POS_KEY].shape[1]}"
        )
    if not mapping.demo_only and mapping.action.kind == "next_state":
        state = frames["observation.state"]
        frames["action"] = np.concatenate([state[1:], state[-1:]])
        names["action"] = list(names["observation.state"])
    return Episode(path, mapping.instruction_for(path), frames, names, sizes, int(ticks[0]))


def _calibration(map_path: Path, mapping: McapMap, episode: Episode) -> dict[str, CameraCalibration]:
    """The mapped cameras' calibrations (width/height default to the recorded image size)."""
    out: dict[str, CameraCalibration] = {}
    for name, cam in mapping.cameras.items():
        if cam.calibration is None:
            continue
        height, width = episode.recorded_sizes[name]
        entry = {"width": width, "height": height, **cam.calibration}
        out[CAMERA_PREFIX + name] = parse_camera(
            f"{map_path}: cameras.{name}.calibration", CAMERA_PREFIX + name, entry
        )
    return out


def _features(episode: Episode, traces: dict[str, dict]) -> dict[str, dict]:
    features: dict[str, dict] = {}
    for key, values in episode.frames.items():
        if key.startswith(CAMERA_PREFIX):
            features[key] = {"dtype": "video", "shape": list(values.shape[1:]), "names": None}
    for key in ("observation.state", EEF_POS_KEY):
        if key in episode.frames:
            features[key] = {
                "dtype": "float32",
                "shape": [episode.frames[key].shape[1]],
                "names": episode.names[key],
            }
    features.update(traces)
    if "action" in episode.frames:
        shape = [episode.frames["action"].shape[1]]
        features["action"] = {"dtype": "float32", "shape": shape, "names": episode.names["action"]}
    return features


def _check_like_first(episode: Episode, first: Episode, features: dict[str, dict]) -> None:
    for key, values in episode.frames.items():
        expected = features[key]["shape"]
        if list(values.shape[1:]) != list(expected):
            raise DatasetError(
                episode.path,
                f"{key}: shape {list(values.shape[1:])} differs from {expected} of {first.path.name} "
                "(every episode of a dataset has the same features; use cameras.<name>.resize for images)",
            )
        if key in first.names and episode.names[key] != first.names[key]:
            raise DatasetError(
                episode.path, f"{key}: names {episode.names[key]} differ from {first.names[key]}"
            )


def import_mcap(
    source: str | Path, map_path: str | Path, out: str | Path, files: Sequence[Path] | None = None
) -> dict[str, Any]:
    """Import MCAP recordings as a new LeRobot v3.0 dataset.

    Args:
        source: One ``.mcap`` file (one episode) or a directory of them (one episode each, sorted).
        map_path: The map file (:class:`framework.data.mcap_io.mapping.McapMap`).
        out: The dataset directory to create (must not exist).
        files: Explicit files instead of listing ``source``.

    Returns:
        ``{"root", "episodes", "frames", "features"}``.

    Raises:
        DatasetError / ConfigValidationError: Bad map file, missing topic, bad message; nothing is written.
    """
    from framework.data.writer import LeRobotV3Writer

    map_path, out = Path(map_path), Path(out)
    mapping = load_map(map_path)
    if out.exists():
        raise InvalidInputError(f"{out}: already exists; choose a new dataset directory")
    paths = list(files) if files is not None else _collect_files(Path(source))
    first = read_episode(paths[0], mapping)
    calibration = _calibration(map_path, mapping, first)
    traced = static_cameras(calibration) if EEF_POS_KEY in first.frames else []
    features = _features(first, trace_features(traced))
    sources: list[dict[str, Any]] = []
    frames = 0
    with LeRobotV3Writer(
        out, mapping.fps, features, mapping.robot_type, use_videos=mapping.use_videos, vcodec=mapping.vcodec
    ) as writer:
        for i, path in enumerate(paths):
            episode = first if i == 0 else read_episode(path, mapping)
            _check_like_first(episode, first, features)
            columns = dict(episode.frames)
            if traced:
                columns.update(compute_traces(columns[EEF_POS_KEY], calibration, traced))
            writer.add_episode(columns, task=episode.task)
            length = len(next(iter(episode.frames.values())))
            frames += length
            sources.append({"file": path.name, "start_time_ns": episode.start_ns, "frames": length})
        if calibration:
            writer.write_meta_json("cameras.json", {k: c.to_json() for k, c in calibration.items()})
        writer.write_meta_json("mcap.json", {"fps": mapping.fps, "episodes": sources})
        if mapping.pairing is not None:
            pairs = mapping.pairing.pairs or [[i, i] for i in range(len(paths))]
            writer.write_meta_json(
                "pairing.json", {"paired_with": mapping.pairing.paired_with, "pairs": pairs}
            )
    return {"root": str(out), "episodes": len(paths), "frames": frames, "features": list(features)}
