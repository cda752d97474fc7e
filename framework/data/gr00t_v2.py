"""Reader of GR00T's LeRobot v2.x datasets (``meta/modality.json``), with the interface of LeRobotV3Dataset.

Layout (Isaac-GR00T / RoboCasa, lerobot <= 0.3 "v2.0"/"v2.1")::

    meta/info.json          codebase_version "v2.x", fps, features, chunks_size, data_path / video_path
                            templates using {episode_chunk}, {episode_index} and {video_key}
    meta/episodes.jsonl     one line per episode: {"episode_index", "tasks", "length"}
    meta/tasks.jsonl        one line per task: {"task_index", "task"}
    meta/modality.json      named state/action slices, camera and annotation keys (framework/data/modality.py)
    meta/stats.json         aggregated stats per feature (optional: computed from the data when absent)
    meta/episodes_stats.jsonl  v2.1 per-episode stats (optional)
    data/chunk-XXX/episode_XXXXXX.parquet        one file per episode, vectors as list<float> columns
    videos/chunk-XXX/<video key>/episode_XXXXXX.mp4  one file per episode and camera, frame f at f / fps

What it presents on top of the stored columns:

- ``state.<name>`` / ``action.<name>``: the modality.json slices of ``observation.state`` / ``action``
  (the full vectors stay available under their own keys), with sliced statistics;
- ``task_index``: the instruction column (``annotation.human.action.task_description`` when
  modality.json declares it, else the stored ``task_index``), indexing ``tasks``;
- cameras under their stored keys (``observation.images.<name>``); ``read_frames`` also takes the
  modality alias ``video.<name>``. The cameras are modality.json's ``video`` entries, as GR00T's loader
  takes them (a ``dtype: video`` feature of info.json that modality.json does not list, e.g.
  ``observation.images.egoview`` of NVIDIA's ``robot_sim.PickNPlace``, has no files and is left out);
  without a ``video`` section, every camera feature of info.json;
- frames by timestamp: row ``f`` shows the video frame at its parquet ``timestamp`` (as lerobot decodes;
  ``robot_sim.PickNPlace``'s timestamps start at 0.05 s, its videos at 0), or at ``f / fps`` without a
  ``timestamp`` column.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from framework.core.errors import DatasetError, did_you_mean
from framework.data.episodic import EpisodicDataset
from framework.data.images import decode_image
from framework.data.lfs import lfs_pointer_error
from framework.data.meta import (
    CAMERA_DTYPES,
    INFO_PATH,
    STATS_PATH,
    EpisodeInfo,
    VideoSegment,
    check_schema,
    check_totals,
    load_info,
    parquet_error,
    read_json,
    read_parquet,
)
from framework.data.modality import Modality, load_modality
from framework.data.stats import Stats, aggregate_stats, feature_stats, stats_from_json
from framework.data.video import VideoDecoder, video_frame_times

V2_VERSIONS = ("v2.0", "v2.1")  # codebase_version values this reader accepts
EPISODES_PATH = "meta/episodes.jsonl"  # episode list
TASKS_PATH = "meta/tasks.jsonl"  # task strings
EPISODES_STATS_PATH = "meta/episodes_stats.jsonl"  # v2.1 per-episode stats
_NUMERIC = ("float32", "float64", "int32", "int64", "bool")  # dtypes whose stats are computed when missing
_SKIP_STATS = ("index", "frame_index", "episode_index", "timestamp", "task_index")  # bookkeeping columns

__all__ = ["V2_VERSIONS", "Gr00tV2Dataset"]


def read_jsonl(path: Path) -> list[dict]:
    """Parse a JSON-lines file of objects; a missing or malformed file raises DatasetError naming the line."""
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError as exc:
        raise DatasetError(path, "file is missing") from exc
    rows = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            pointer = lfs_pointer_error(path, "JSON-lines file")
            raise pointer or DatasetError(path, f"line {number}: malformed JSON: {exc}") from exc
        if not isinstance(row, dict):
            raise DatasetError(path, f"line {number}: expected a JSON object")
        rows.append(row)
    return rows


def _load_tasks(root: Path) -> list[str]:
    path = root / TASKS_PATH
    rows = read_jsonl(path)
    try:
        by_index = {int(r["task_index"]): str(r["task"]) for r in rows}
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(path, f"every line needs 'task_index' (int) and 'task' (string): {exc}") from exc
    if sorted(by_index) != list(range(len(rows))):
        raise DatasetError(path, f"task_index values must be 0..{len(rows) - 1}, got {sorted(by_index)}")
    return [by_index[i] for i in range(len(rows))]


class Gr00tV2Dataset(EpisodicDataset):
    """A GR00T-style LeRobot v2.x dataset on disk (same interface as :class:`LeRobotV3Dataset`).

    Args:
        root: The dataset directory (holding ``meta/``, ``data/`` and ``videos/``).
        validate: Check at once that every episode's parquet file has ``length`` rows (footers only).
        max_cached_files: Episode parquet files whose decoded columns are kept in memory.
    """

    def __init__(self, root: str | Path, validate: bool = True, max_cached_files: int = 8) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(self.root, "dataset directory does not exist")
        self.max_cached_files = max_cached_files
        self.info = load_info(self.root, V2_VERSIONS)
        if any(f["dtype"] == "video" for f in self.info["features"].values()) and not self.info.get(
            "video_path"
        ):
            raise DatasetError(self.root / INFO_PATH, "video features are declared but video_path is missing")
        self.modality: Modality = load_modality(self.root, self.info["features"])
        self._cameras = self._modality_cameras()
        self._tasks = _load_tasks(self.root)
        self._episodes = self._load_episodes()
        check_totals(self.root, self.info, self._episodes)
        self._features = self._presented_features()
        self._raw_stats: dict[str, Stats] | None = None
        self._init_caches()
        if validate:
            for ep in self._episodes:
                self._check_data_file(ep)

    # ----------------------------------------------------------------------------------- metadata

    def _init_caches(self) -> None:
        self._files: OrderedDict[Path, dict[str, np.ndarray]] = OrderedDict()
        self._episode_stats: dict[int, dict[str, Stats]] | None = None
        self._decoder = VideoDecoder()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for key in ("_files", "_episode_stats", "_decoder"):
            state.pop(key)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._init_caches()

    def _modality_cameras(self) -> list[str]:
        """Camera features in info.json order: those modality.json's ``video`` section lists (or all)."""
        stored = [k for k, f in self.info["features"].items() if f["dtype"] in CAMERA_DTYPES]
        listed = set(self.modality.videos.values())
        return [k for k in stored if k in listed] if listed else stored

    @property
    def video_keys(self) -> list[str]:
        """Camera features stored as mp4 (modality.json's video list)."""
        return [k for k in self._cameras if self.info["features"][k]["dtype"] == "video"]

    @property
    def image_keys(self) -> list[str]:
        """Camera features stored as images in the parquet files (modality.json's video list)."""
        return [k for k in self._cameras if self.info["features"][k]["dtype"] == "image"]

    @property
    def camera_keys(self) -> list[str]:
        """The cameras (modality.json's video list, in info.json order) under their stored keys."""
        return list(self._cameras)

    def _chunk(self, episode: int) -> int:
        return episode // int(self.info.get("chunks_size", 1000))

    def _load_episodes(self) -> list[EpisodeInfo]:
        path = self.root / EPISODES_PATH
        episodes: dict[int, EpisodeInfo] = {}
        video_keys = self.video_keys
        for number, row in enumerate(read_jsonl(path), 1):
            try:
                index, length = int(row["episode_index"]), int(row["length"])
            except (KeyError, TypeError, ValueError) as exc:
                raise DatasetError(path, f"line {number}: needs 'episode_index' and 'length' (ints)") from exc
            if index in episodes:
                raise DatasetError(path, f"line {number}: episode {index} is listed twice")
            episodes[index] = EpisodeInfo(
                index=index,
                length=length,
                tasks=tuple(str(t) for t in row.get("tasks") or ()),
                data_chunk_index=self._chunk(index),
                data_file_index=index,
                dataset_from_index=0,
                dataset_to_index=length,
                videos={
                    k: VideoSegment(self._chunk(index), index, 0.0, length / self.fps) for k in video_keys
                },
            )
        ordered = [episodes[i] for i in sorted(episodes)]
        if [e.index for e in ordered] != list(range(len(ordered))):
            raise DatasetError(path, f"episode indices must be 0..{len(ordered) - 1}")
        start = 0  # v2 keeps no global row range: the running sum of lengths, as the `index` column holds
        for i, ep in enumerate(ordered):
            ordered[i] = EpisodeInfo(
                **{**ep.__dict__, "dataset_from_index": start, "dataset_to_index": start + ep.length}
            )
            start += ep.length
        return ordered

    def _presented_features(self) -> dict[str, dict]:
        features = {
            k: f
            for k, f in self.info["features"].items()
            if f["dtype"] not in CAMERA_DTYPES or k in self._cameras
        }
        for key, piece in self.modality.slices.items():
            original = features[piece.original_key]
            names = original.get("names")
            if isinstance(names, dict):  # lerobot v2 sometimes nests {"motors": [...]}
                names = next(iter(names.values()), None)
            sliced = names[piece.start : piece.end] if isinstance(names, list) else None
            features[key] = {"dtype": original["dtype"], "shape": [piece.end - piece.start], "names": sliced}
        for column in self.modality.annotations.values():
            features.setdefault(column, {"dtype": "int64", "shape": [1], "names": None})
        features.setdefault("task_index", {"dtype": "int64", "shape": [1], "names": None})
        return features

    @property
    def features(self) -> dict[str, dict]:
        """The stored features plus the modality slices ``state.<name>`` / ``action.<name>``."""
        return self._features

    # ---------------------------------------------------------------------------------- statistics

    def _stats_features(self) -> list[str]:
        return [
            k
            for k, f in self.info["features"].items()
            if f["dtype"] in _NUMERIC and k not in _SKIP_STATS and not k.startswith("annotation.")
        ]

    def _with_slices(self, stats: dict[str, Stats]) -> dict[str, Stats]:
        out = dict(stats)
        for key, piece in self.modality.slices.items():
            if piece.original_key in stats:
                out[key] = {
                    name: (value if name == "count" else np.asarray(value)[piece.start : piece.end])
                    for name, value in stats[piece.original_key].items()
                }
        return out

    @property
    def stats(self) -> dict[str, Stats]:
        """``meta/stats.json`` plus sliced stats of the modality keys; computed from the data when absent."""
        if self._raw_stats is None:
            path = self.root / STATS_PATH
            if path.exists():
                data = read_json(path)
                if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
                    raise DatasetError(path, "expected {feature: {stat: list}}")
                self._raw_stats = stats_from_json(data)
            else:
                self._raw_stats = aggregate_stats([self.episode_stats(e.index) for e in self._episodes])
        return self._with_slices(self._raw_stats)

    def episode_stats(self, index: int) -> dict[str, Stats]:
        """Per-episode stats (``meta/episodes_stats.jsonl`` when present, else computed from the data)."""
        self.episode(index)
        if self._episode_stats is None:
            self._episode_stats = {}
            path = self.root / EPISODES_STATS_PATH
            if path.exists():
                for row in read_jsonl(path):
                    self._episode_stats[int(row["episode_index"])] = stats_from_json(row.get("stats", {}))
        if index not in self._episode_stats:
            columns = self._read_stored(index, self._stats_features())
            self._episode_stats[index] = {
                k: feature_stats(v.reshape(len(v), -1).astype(np.float64)) for k, v in columns.items()
            }
        return self._with_slices(self._episode_stats[index])

    # ------------------------------------------------------------------------------------ frames

    def data_file(self, episode: int) -> Path:
        """The parquet file holding an episode's frames."""
        self.episode(episode)
        try:
            relative = self.info["data_path"].format(
                episode_chunk=self._chunk(episode), episode_index=episode
            )
        except (KeyError, IndexError, ValueError) as exc:
            raise DatasetError(self.root / INFO_PATH, f"data_path template is invalid: {exc}") from exc
        return self.root / relative

    def video_file(self, key: str, episode: int) -> Path:
        """The mp4 file of one camera and episode."""
        try:
            relative = self.info["video_path"].format(
                episode_chunk=self._chunk(episode), video_key=key, episode_index=episode
            )
        except (KeyError, IndexError, ValueError) as exc:
            raise DatasetError(self.root / INFO_PATH, f"video_path template is invalid: {exc}") from exc
        return self.root / relative

    def _check_data_file(self, ep: EpisodeInfo) -> list[str]:
        """Check an episode's parquet footer (row count, column types); return its column names."""
        path = self.data_file(ep.index)
        if not path.exists():
            raise DatasetError(path, f"episode {ep.index}: parquet file is missing")
        try:
            parquet = pq.ParquetFile(path)
            rows, schema = parquet.metadata.num_rows, parquet.schema_arrow
        except Exception as exc:  # pyarrow raises several types for a damaged footer
            raise parquet_error(path, exc) from exc
        check_schema(path, schema, self.info["features"], require_all=False)
        if rows != ep.length:
            raise DatasetError(
                path,
                f"episode {ep.index}: {EPISODES_PATH} gives {ep.length} frames but the file has {rows} rows",
            )
        return list(schema.names)

    def _read_stored(self, episode: int, keys: list[str]) -> dict[str, np.ndarray]:
        """Stored columns of one episode's parquet file (scalar (N, 1) lists flattened to (N,))."""
        declared = "are missing (declared in meta/info.json or modality.json)"
        columns = self._cached_file_columns(self.data_file(episode), keys, episode, declared)
        return {k: v[:, 0] if v.ndim == 2 and v.shape[1] == 1 else v for k, v in columns.items()}

    def read_columns(self, episode: int, keys: list[str]) -> dict[str, np.ndarray]:
        """Read numeric features of a whole episode.

        Args:
            episode: Episode index.
            keys: Feature names (not cameras): stored columns, ``state.<name>`` / ``action.<name>``
                slices, or ``task_index`` (the instruction column, see the module docstring).

        Returns:
            ``{key: array}``: (N, D) for vector features, (N,) for scalar ones (N = episode length).
        """
        for key in keys:
            if key not in self.features:
                raise KeyError(f"unknown feature {key!r}{did_you_mean(key, self.features)}")
            if self.features[key]["dtype"] in CAMERA_DTYPES:
                raise KeyError(f"{key!r} is a camera feature: use read_frames")
        self.episode(episode)
        stored = []
        for key in keys:
            if key in self.modality.slices:
                stored.append(self.modality.slices[key].original_key)
            elif key == "task_index":
                stored.append(self.modality.instruction_column or "task_index")
            else:
                stored.append(key)
        columns = self._read_stored(episode, list(dict.fromkeys(stored)))
        out = {}
        for key, source in zip(keys, stored, strict=True):
            values = columns[source]
            if key in self.modality.slices:
                piece = self.modality.slices[key]
                values = values[:, piece.start : piece.end]
            out[key] = np.array(values)
        return out

    def frame_times(self, episode: int) -> np.ndarray:
        """Video time (seconds) of each row of an episode: its ``timestamp`` column, else ``f / fps``.

        Returns:
            float64 array (N,), N = episode length.
        """
        length = self.episode(episode).length
        if "timestamp" not in self.info["features"]:
            return np.arange(length) / self.fps
        times = np.asarray(self._read_stored(episode, ["timestamp"])["timestamp"], np.float64).reshape(-1)
        if times.shape != (length,) or not np.isfinite(times).all():
            raise DatasetError(
                self.data_file(episode),
                f"episode {episode}: column 'timestamp' must hold {length} finite times (seconds)",
            )
        return times

    def verify_files(self) -> None:
        """Read every episode's numeric columns and check its video files against its rows.

        What opening does not (it reads parquet footers only): per episode, the stored numeric columns of
        its parquet file are read and checked against ``meta/info.json`` (a declared column the file lacks
        is left to the first read, as on opening); per episode and camera stored as mp4, the file exists
        and opens, it has a frame within half a frame period of every row's timestamp (so a video with
        fewer frames than the rows need fails; more frames, as ``robot_sim.PickNPlace``'s leading frame,
        pass), and the frames of the first and last rows decode at ``meta/info.json``'s size. Images in
        parquet are not decoded.

        Raises:
            DatasetError: Naming the file, the episode and the camera.
        """
        numeric = [k for k, f in self.info["features"].items() if f["dtype"] in _NUMERIC]
        for ep in self._episodes:
            names = self._check_data_file(ep)
            self._read_stored(ep.index, [k for k in numeric if k in names])
            times = self.frame_times(ep.index)
            for key in self.video_keys:
                self._check_video(key, ep, times)

    def _check_video(self, key: str, ep: EpisodeInfo, times: np.ndarray) -> None:
        """Check one episode's mp4 of camera ``key`` against its rows' timestamps ``times`` (N,) seconds."""
        path = self.video_file(key, ep.index)
        try:
            stored = video_frame_times(path)
        except DatasetError as exc:
            raise DatasetError(path, f"episode {ep.index}, {key}: {exc.message}") from exc
        tolerance = 0.5 / self.fps
        if stored.size:
            after = np.clip(np.searchsorted(stored, times), 0, stored.size - 1)
            before = np.clip(after - 1, 0, stored.size - 1)
            gap = np.minimum(np.abs(stored[after] - times), np.abs(stored[before] - times))
        else:
            gap = np.full(times.shape, np.inf)
        uncovered = times[gap > tolerance]
        if uncovered.size:
            span = f" ({stored[0]:.3f}..{stored[-1]:.3f} s)" if stored.size else ""
            frames = f"{stored.size} frames{span}"
            raise DatasetError(
                path,
                f"episode {ep.index}, {key}: the video has {frames} but {self.data_file(ep.index).name} has "
                f"{ep.length} rows at {times[0]:.3f}..{times[-1]:.3f} s; {uncovered.size} row(s) have no "
                f"frame within {tolerance:.4f} s (first at {uncovered[0]:.3f} s): the video is truncated or "
                "shorter than the episode",
            )
        self.read_frames(key, ep.index, [0, ep.length - 1])

    def read_frames(self, key: str, episode: int, frame_indices: np.ndarray | list[int]) -> np.ndarray:
        """Read camera frames of one episode (row ``f``: the video frame at its ``timestamp``).

        Args:
            key: A camera feature (``observation.images.<name>``) or its modality alias ``video.<name>``.
            episode: Episode index.
            frame_indices: Frame indices within the episode, shape (T,).

        Returns:
            uint8 array (T, H, W, 3), RGB.
        """
        key = self.modality.videos.get(key, key)
        if key not in self.camera_keys:
            names = [*self.camera_keys, *self.modality.videos]
            raise KeyError(f"{key!r} is not a camera feature{did_you_mean(key, names)}")
        ep = self.episode(episode)
        frames = np.asarray(frame_indices, dtype=np.int64).reshape(-1)
        if frames.size and (frames.min() < 0 or frames.max() >= ep.length):
            raise IndexError(f"episode {episode} has {ep.length} frames; asked for frames {frames.tolist()}")
        height, width = self.info["features"][key]["shape"][:2]
        if frames.size == 0:
            return np.zeros((0, height, width, 3), np.uint8)
        if self.info["features"][key]["dtype"] == "video":
            path = self.video_file(key, episode)
            try:
                out = self._decoder.decode(
                    path, self.frame_times(episode)[frames], tolerance_s=0.5 / self.fps
                )
            except DatasetError as exc:
                raise DatasetError(path, f"episode {episode}, {key}: {exc.message}") from exc
        else:
            path = self.data_file(episode)
            cells = read_parquet(path, [key]).column(key).combine_chunks().field("bytes")
            out = np.stack([decode_image(cells[int(f)].as_py()) for f in frames])
        if out.shape[1:3] != (height, width):
            raise DatasetError(
                path,
                f"episode {episode}, {key}: frames are {out.shape[1:3]} (H, W), "
                f"meta/info.json says {(height, width)}",
            )
        return out
