"""Writer of LeRobotDataset v3.0 directories, in the layout lerobot 0.4.4 writes.

Episodes are added one at a time: their frames go to the data parquet (one row group per episode) and,
for videos, to one mp4 per camera (episodes back to back, AV1 by default). :meth:`LeRobotV3Writer.finalize`
writes ``meta/`` and moves the dataset into place. Everything is first written to a hidden sibling
directory, so a failure (or :meth:`LeRobotV3Writer.abort`) never leaves a half-written dataset at ``root``.

Example::

    with LeRobotV3Writer(root, fps=20, features=features, robot_type="panda") as writer:
        writer.add_episode({"observation.state": state, "action": action, "observation.images.front": rgb},
                           task="pick the red block")
    # leaving the block finalizes; an exception inside it aborts instead
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import uuid
import weakref
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from framework.data.images import encode_png
from framework.data.meta import (
    CAMERA_DTYPES,
    CODEBASE_VERSION,
    INFO_PATH,
    STATS_PATH,
    TASKS_PATH,
    write_tasks,
)
from framework.data.stats import Stats, aggregate_stats, feature_stats, image_stats, stats_to_json
from framework.data.video import VideoEncoder, check_encodable, probe_video

DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"  # data file template
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"  # video file template
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"  # all episode rows go to this one file
DEFAULT_FEATURES: dict[str, dict] = {  # columns every frame gets, after the user's features
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
_NUMERIC = {
    "float32": pa.float32(),
    "float64": pa.float64(),
    "int64": pa.int64(),
    "int32": pa.int32(),
    "bool": pa.bool_(),
}


def _size_mb(path: Path) -> float:
    return path.stat().st_size / (1024 * 1024) if path.exists() else 0.0


def _cleanup(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)


class LeRobotV3Writer:
    """Writes a LeRobotDataset v3.0.

    Args:
        root: The dataset directory to create (must not exist yet).
        fps: Frames per second.
        features: ``{key: {"dtype", "shape", "names"}}`` for the recorded features, without the default
            ones (timestamp, frame_index, episode_index, index, task_index). Camera features have dtype
            ``"video"`` or ``"image"`` and shape ``[H, W, 3]``; other features are numeric with shape
            ``[1]`` (a scalar column) or ``[D]`` (a fixed-size list column).
        robot_type: Embodiment name stored in ``info.json``.
        use_videos: Store cameras as mp4 (True) or as PNG images in the data parquet (False).
        vcodec: ``"libsvtav1"`` (AV1, lerobot's default) or ``"h264"`` (libx264, faster).
        chunks_size: Files per chunk directory.
        data_files_size_in_mb: A new data file starts once the current one reaches this size.
        video_files_size_in_mb: A new mp4 starts once the current one reaches this size.
    """

    def __init__(
        self,
        root: str | Path,
        fps: int,
        features: Mapping[str, Mapping[str, Any]],
        robot_type: str | None,
        use_videos: bool = True,
        vcodec: str = "libsvtav1",
        chunks_size: int = 1000,
        data_files_size_in_mb: int = 100,
        video_files_size_in_mb: int = 200,
    ) -> None:
        self.root = Path(root)
        if self.root.exists():
            raise FileExistsError(f"{self.root}: already exists; the writer only creates new datasets")
        self.fps = int(fps)
        self.robot_type = robot_type
        self.use_videos = use_videos
        self.vcodec = vcodec
        self.chunks_size = chunks_size
        self.data_files_size_in_mb = data_files_size_in_mb
        self.video_files_size_in_mb = video_files_size_in_mb
        self.features = self._declare(features)
        self.user_keys = list(features)
        self.camera_keys = [k for k in self.user_keys if self.features[k]["dtype"] in CAMERA_DTYPES]
        self.tmp = self.root.parent / f".{self.root.name}.tmp-{uuid.uuid4().hex[:8]}"
        self.tmp.mkdir(parents=True)
        self._finalizer = weakref.finalize(self, _cleanup, self.tmp)
        self._tasks: dict[str, int] = {}
        self._episode_rows: list[dict[str, Any]] = []
        self._episode_stats: list[dict[str, Stats]] = []
        self._meta_files: dict[str, Any] = {}
        self._num_frames = 0
        self._data_file = (0, 0)  # (chunk, file) being written
        self._data_writer: pq.ParquetWriter | None = None
        self._videos: dict[str, dict[str, Any]] = {}  # key -> {"file": (chunk, file), "encoder", "time"}
        self._done = False
        self._broken = False  # a write failed half-way

    def _declare(self, features: Mapping[str, Mapping[str, Any]]) -> dict[str, dict]:
        out: dict[str, dict] = {}
        for key, spec in features.items():
            if key in DEFAULT_FEATURES:
                raise ValueError(f"feature {key!r} is added by the writer; do not declare it")
            dtype, shape = spec.get("dtype"), [int(s) for s in spec.get("shape", ())]
            if dtype in CAMERA_DTYPES:
                if len(shape) != 3 or shape[2] != 3:
                    raise ValueError(f"camera feature {key!r}: shape must be [H, W, 3], got {shape}")
                if self.use_videos:
                    try:
                        check_encodable(shape[1], shape[0], self.vcodec)
                    except ValueError as exc:
                        raise ValueError(f"camera feature {key!r} (shape {shape}): {exc}") from exc
                names = spec.get("names") or ["height", "width", "channels"]
                out[key] = {"dtype": "video" if self.use_videos else "image", "shape": shape, "names": names}
            elif dtype in _NUMERIC:
                if len(shape) != 1:
                    raise ValueError(f"feature {key!r}: numeric features need shape [1] or [D], got {shape}")
                out[key] = {"dtype": dtype, "shape": shape, "names": spec.get("names")}
            else:
                raise ValueError(f"feature {key!r}: unsupported dtype {dtype!r}")
        out.update({k: dict(v) for k, v in DEFAULT_FEATURES.items()})
        return out

    @property
    def num_episodes(self) -> int:
        """Episodes added so far."""
        return len(self._episode_rows)

    def __enter__(self) -> LeRobotV3Writer:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is not None or self._broken:
            self.abort()
        elif not self._done:
            self.finalize()

    # ----------------------------------------------------------------------------------- episodes

    def add_episode(self, frames: Mapping[str, np.ndarray], task: str) -> int:
        """Append one episode.

        Args:
            frames: ``{key: array}`` for every declared feature: cameras uint8 (T, H, W, 3), vector
                features (T, D), scalar features (T,) or (T, 1).
            task: The episode's instruction.

        Returns:
            The new episode's index.

        Raises:
            ValueError: The frames do not match the declared features (nothing was written). Any other
                error leaves the writer broken: only :meth:`abort` remains.
        """
        if self._done or self._broken:
            raise RuntimeError("the writer is finalized, aborted or broken by an earlier error")
        missing = [k for k in self.user_keys if k not in frames]
        extra = [k for k in frames if k not in self.user_keys]
        if missing or extra:
            raise ValueError(
                f"episode features do not match the declared ones: missing {missing}, unknown {extra}"
            )
        length = len(frames[self.user_keys[0]])
        if length == 0:
            raise ValueError("an episode needs at least one frame")
        index = self.num_episodes
        task_index = self._tasks.get(task, len(self._tasks))
        columns: dict[str, Any] = {}
        stats: dict[str, Stats] = {}
        for key in self.user_keys:
            columns[key], stats_k = self._prepare(key, np.asarray(frames[key]), length)
            stats[key] = stats_k
        defaults = {
            "timestamp": (np.arange(length) / self.fps).astype(np.float32),
            "frame_index": np.arange(length, dtype=np.int64),
            "episode_index": np.full(length, index, dtype=np.int64),
            "index": np.arange(self._num_frames, self._num_frames + length, dtype=np.int64),
            "task_index": np.full(length, task_index, dtype=np.int64),
        }
        for key, values in defaults.items():
            columns[key] = values
            stats[key] = feature_stats(values)
        row: dict[str, Any] = {"episode_index": index, "tasks": [task], "length": length}
        try:  # a failure from here on leaves partial files: the writer can only be aborted
            row.update(self._write_data(columns, length))
            for key in self.camera_keys:
                if self.use_videos:
                    row.update(self._write_video(key, np.asarray(frames[key]), length))
        except BaseException:
            self._broken = True
            raise
        self._tasks.setdefault(task, task_index)
        for key, feature_stat in stats.items():
            for name, value in feature_stat.items():
                row[f"stats/{key}/{name}"] = np.asarray(value).tolist()
        row["meta/episodes/chunk_index"] = 0
        row["meta/episodes/file_index"] = 0
        self._episode_rows.append(row)
        self._episode_stats.append(stats)
        self._num_frames += length
        return index

    def _prepare(self, key: str, values: np.ndarray, length: int) -> tuple[Any, Stats]:
        feature = self.features[key]
        if len(values) != length:
            raise ValueError(f"{key}: {len(values)} frames, but {self.user_keys[0]} has {length}")
        if feature["dtype"] in CAMERA_DTYPES:
            if values.dtype != np.uint8 or values.shape[1:] != tuple(feature["shape"]):
                raise ValueError(
                    f"{key}: expected uint8 (T, {', '.join(map(str, feature['shape']))}), got "
                    f"{values.dtype} {values.shape}"
                )
            stats = image_stats(values)
            if self.use_videos:
                return None, stats
            cells = [{"bytes": encode_png(img), "path": f"frame-{f:06d}.png"} for f, img in enumerate(values)]
            return cells, stats
        (dim,) = feature["shape"]
        if dim == 1 and values.ndim == 1:
            values = values[:, None]
        if values.shape != (length, dim):
            raise ValueError(f"{key}: expected shape ({length}, {dim}), got {values.shape}")
        values = values.astype(np.dtype(feature["dtype"]))
        return (values[:, 0] if dim == 1 else values), feature_stats(values)

    def _schema(self) -> pa.Schema:
        fields, hf = [], {}
        for key, feature in self.features.items():
            dtype = feature["dtype"]
            if dtype == "video":
                continue
            if dtype == "image":
                fields.append(pa.field(key, pa.struct([("bytes", pa.binary()), ("path", pa.string())])))
                hf[key] = {"_type": "Image"}
            elif feature["shape"] == [1]:
                fields.append(pa.field(key, _NUMERIC[dtype]))
                hf[key] = {"dtype": dtype, "_type": "Value"}
            else:
                fields.append(pa.field(key, pa.list_(_NUMERIC[dtype], feature["shape"][0])))
                hf[key] = {
                    "feature": {"dtype": dtype, "_type": "Value"},
                    "length": feature["shape"][0],
                    "_type": "List",
                }
        return pa.schema(fields, metadata={"huggingface": json.dumps({"info": {"features": hf}})})

    def _next_file(self, chunk: int, file: int) -> tuple[int, int]:
        return (chunk + 1, 0) if file + 1 >= self.chunks_size else (chunk, file + 1)

    def _write_data(self, columns: dict[str, Any], length: int) -> dict[str, int]:
        schema = self._schema()
        arrays = []
        for field in schema:
            values = columns[field.name]
            if pa.types.is_fixed_size_list(field.type):
                flat = pa.array(np.ascontiguousarray(values).reshape(-1), type=field.type.value_type)
                arrays.append(pa.FixedSizeListArray.from_arrays(flat, field.type.list_size))
            else:
                arrays.append(pa.array(values, type=field.type))
        table = pa.Table.from_arrays(arrays, schema=schema)
        chunk, file = self._data_file
        path = self.tmp / DATA_PATH.format(chunk_index=chunk, file_index=file)
        if self._data_writer is None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._data_writer = pq.ParquetWriter(path, schema=schema, compression="snappy")
        self._data_writer.write_table(table, row_group_size=max(length, 1))
        meta = {
            "data/chunk_index": chunk,
            "data/file_index": file,
            "dataset_from_index": self._num_frames,
            "dataset_to_index": self._num_frames + length,
        }
        if _size_mb(path) >= self.data_files_size_in_mb:
            self._data_writer.close()
            self._data_writer = None
            self._data_file = self._next_file(chunk, file)
        return meta

    def _write_video(self, key: str, frames: np.ndarray, length: int) -> dict[str, Any]:
        state = self._videos.setdefault(key, {"file": (0, 0), "encoder": None, "time": 0.0})
        chunk, file = state["file"]
        path = self.tmp / VIDEO_PATH.format(video_key=key, chunk_index=chunk, file_index=file)
        if state["encoder"] is None:
            path.parent.mkdir(parents=True, exist_ok=True)
            height, width = self.features[key]["shape"][:2]
            state["encoder"] = VideoEncoder(path, self.fps, width=width, height=height, codec=self.vcodec)
            state["time"] = 0.0
        state["encoder"].add(frames)
        start = state["time"]
        state["time"] = start + length / self.fps  # a float sum, as lerobot accumulates durations
        meta = {
            f"videos/{key}/chunk_index": chunk,
            f"videos/{key}/file_index": file,
            f"videos/{key}/from_timestamp": start,
            f"videos/{key}/to_timestamp": state["time"],
        }
        if _size_mb(path) >= self.video_files_size_in_mb:
            state["encoder"].close()
            state["encoder"] = None
            state["file"] = self._next_file(chunk, file)
        return meta

    # ------------------------------------------------------------------------------------ finishing

    def write_meta_json(self, name: str, data: Any) -> None:
        """Add a JSON file to ``meta/`` (written at :meth:`finalize`), e.g. ``"cameras.json"``."""
        if name in ("info.json", "stats.json") or "/" in name:
            raise ValueError(f"meta file name {name!r} is reserved or not a plain file name")
        json.dumps(data)  # fail now, not at finalize, on non-JSON data
        self._meta_files[name] = data

    def _close_streams(self) -> None:
        if self._data_writer is not None:
            self._data_writer.close()
            self._data_writer = None
        for state in self._videos.values():
            if state["encoder"] is not None:
                state["encoder"].close()
                state["encoder"] = None

    def _write_json(self, relative: str, data: Any) -> None:
        path = self.tmp / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=4, ensure_ascii=False))

    def finalize(self) -> Path:
        """Write the metadata and move the dataset to ``root``.

        Returns:
            The dataset root.
        """
        if self._done or self._broken:
            raise RuntimeError("the writer is finalized, aborted or broken by an earlier error; abort() it")
        if not self._episode_rows:
            self.abort()
            raise ValueError(f"{self.root}: no episodes were added; nothing was written")
        try:
            self._close_streams()
            (self.tmp / EPISODES_PATH).parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(
                pa.Table.from_pylist(self._episode_rows), self.tmp / EPISODES_PATH, compression="snappy"
            )
            write_tasks(self.tmp / TASKS_PATH, sorted(self._tasks, key=self._tasks.get))
            features = {k: dict(v) for k, v in self.features.items()}
            for key in self.camera_keys:
                if self.use_videos:
                    first = self.tmp / VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0)
                    features[key]["info"] = probe_video(first)
            info = {
                "codebase_version": CODEBASE_VERSION,
                "robot_type": self.robot_type,
                "total_episodes": self.num_episodes,
                "total_frames": self._num_frames,
                "total_tasks": len(self._tasks),
                "chunks_size": self.chunks_size,
                "data_files_size_in_mb": self.data_files_size_in_mb,
                "video_files_size_in_mb": self.video_files_size_in_mb,
                "fps": self.fps,
                "splits": {"train": f"0:{self.num_episodes}"},
                "data_path": DATA_PATH,
                "video_path": VIDEO_PATH if self.use_videos and self.camera_keys else None,
                "features": features,
            }
            self._write_json(INFO_PATH, info)
            self._write_json(STATS_PATH, stats_to_json(aggregate_stats(self._episode_stats)))
            for name, data in self._meta_files.items():
                self._write_json(f"meta/{name}", data)
            if self.root.exists():
                raise FileExistsError(f"{self.root}: appeared while writing; the new dataset was discarded")
            os.replace(self.tmp, self.root)
        except BaseException:
            self.abort()
            raise
        self._finalizer.detach()
        self._done = True
        return self.root

    def abort(self) -> None:
        """Discard everything written so far (``root`` is left untouched)."""
        with contextlib.suppress(Exception):  # a broken stream must not keep the temporary directory
            self._close_streams()
        _cleanup(self.tmp)
        self._finalizer.detach()
        self._done = True
