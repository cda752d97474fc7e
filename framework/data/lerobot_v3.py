"""Reader of LeRobotDataset v3.0 directories (pyarrow + PyAV, no lerobot import).

Layout (see ``framework/data/README.md``)::

    meta/info.json                      codebase_version "v3.0", fps, features, path templates, totals
    meta/tasks.parquet                  task string (pandas index ``__index_level_0__``) -> task_index
    meta/episodes/chunk-*/file-*.parquet  one row per episode: length, data file, global row range,
                                          per-camera video file and time range, per-episode stats
    meta/stats.json                     aggregated stats per feature
    data/chunk-*/file-*.parquet         one row per frame (several episodes per file)
    videos/<key>/chunk-*/file-*.mp4     one stream per camera, episodes back to back

Problems with the files raise :class:`~framework.core.errors.DatasetError` naming the file and, where it
applies, the episode and key.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from framework.core.errors import DatasetError, did_you_mean
from framework.data.episodic import EpisodicDataset
from framework.data.images import decode_image
from framework.data.lfs import lfs_pointer_error
from framework.data.meta import (
    CAMERA_DTYPES,
    INFO_PATH,
    EpisodeInfo,
    VideoSegment,
    check_schema,
    check_totals,
    column_to_numpy,
    load_episodes,
    load_info,
    load_stats,
    load_tasks,
    read_parquet,
)
from framework.data.stats import Stats
from framework.data.video import VideoDecoder

__all__ = ["EpisodeInfo", "LeRobotV3Dataset", "VideoSegment"]


class LeRobotV3Dataset(EpisodicDataset):
    """A LeRobotDataset v3.0 on disk.

    Args:
        root: The dataset directory (holding ``meta/``, ``data/`` and, for videos, ``videos/``).
        validate: Check at once that every data file's rows match ``meta/episodes`` (reads only the
            ``episode_index`` and ``index`` columns); otherwise each file is checked on first use.
        max_cached_files: Data parquet files whose decoded columns are kept in memory.
    """

    def __init__(self, root: str | Path, validate: bool = True, max_cached_files: int = 4) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(self.root, "dataset directory does not exist")
        self.max_cached_files = max_cached_files
        self.info = load_info(self.root)
        self._tasks = load_tasks(self.root)
        self._episodes, self._episode_files = load_episodes(self.root, self.video_keys)
        check_totals(self.root, self.info, self._episodes)
        self._stats = load_stats(self.root)
        self._rows: dict[int, tuple[int, int]] = {}  # episode -> (first row, stop row) in its data file
        self._by_file: dict[tuple[int, int], list[EpisodeInfo]] = {}  # (chunk, file) -> its episodes
        for ep in self._episodes:
            self._by_file.setdefault((ep.data_chunk_index, ep.data_file_index), []).append(ep)
        self._init_caches()
        if validate:
            for chunk, file in sorted(self._by_file):
                self._check_data_file(chunk, file)

    # ----------------------------------------------------------------------------------- metadata

    def _init_caches(self) -> None:
        self._files: OrderedDict[Path, dict[str, Any]] = OrderedDict()
        self._images: OrderedDict[tuple[str, int], pa.Array] = OrderedDict()  # (key, episode) -> PNG bytes
        self._row_groups: dict[Path, np.ndarray] = {}  # data file -> row-group start rows
        self._episode_stats: dict[int, dict[str, Stats]] = {}
        self._decoder = VideoDecoder()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for key in ("_files", "_images", "_row_groups", "_episode_stats", "_decoder"):
            state.pop(key)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._init_caches()

    @property
    def features(self) -> dict[str, dict]:
        """``meta/info.json`` features: ``{key: {"dtype", "shape", "names", ...}}``."""
        return self.info["features"]

    @property
    def stats(self) -> dict[str, Stats]:
        """``meta/stats.json`` as arrays (``{}`` when the file is absent)."""
        return self._stats

    def episode_stats(self, index: int) -> dict[str, Stats]:
        """The per-episode ``stats/<feature>/<stat>`` columns of ``meta/episodes`` as arrays."""
        self.episode(index)
        if index not in self._episode_stats:
            path = self._episode_files[index]
            names = [n for n in pq.read_schema(path).names if n.startswith("stats/")]
            table = read_parquet(path, ["episode_index", *names])
            for row in table.to_pylist():
                parsed: dict[str, Stats] = {}
                for name in names:
                    feature, stat = name.removeprefix("stats/").rsplit("/", 1)
                    parsed.setdefault(feature, {})[stat] = np.asarray(row[name])
                self._episode_stats[int(row["episode_index"])] = parsed
        return self._episode_stats[index]

    # ------------------------------------------------------------------------------------ frames

    def data_file(self, episode: int) -> Path:
        """The data parquet file holding an episode's frames."""
        ep = self.episode(episode)
        return self._data_path(ep.data_chunk_index, ep.data_file_index)

    def _data_path(self, chunk: int, file: int) -> Path:
        try:
            return self.root / self.info["data_path"].format(chunk_index=chunk, file_index=file)
        except (KeyError, IndexError, ValueError) as exc:
            raise DatasetError(self.root / INFO_PATH, f"data_path template is invalid: {exc}") from exc

    def _check_data_file(self, chunk: int, file: int) -> None:
        path = self._data_path(chunk, file)
        in_file = self._by_file[(chunk, file)]
        table = read_parquet(path, ["episode_index", "index"])
        check_schema(path, pq.read_schema(path), self.features)
        episode_col = column_to_numpy(table.column("episode_index"))
        index_col = column_to_numpy(table.column("index"))
        for ep in in_file:
            rows = np.flatnonzero(episode_col == ep.index)
            expected = np.arange(ep.dataset_from_index, ep.dataset_to_index)
            contiguous = len(rows) == 0 or rows[-1] - rows[0] + 1 == len(rows)
            if len(rows) != ep.length or not contiguous or not np.array_equal(index_col[rows], expected):
                raise DatasetError(
                    path,
                    f"episode {ep.index}: meta/episodes gives {ep.length} frames (index "
                    f"{ep.dataset_from_index}..{ep.dataset_to_index - 1}) but this file has {len(rows)} "
                    f"rows of that episode" + ("" if contiguous else " (not contiguous)"),
                )
            self._rows[ep.index] = (int(rows[0]), int(rows[0]) + ep.length)

    def _file_columns(self, path: Path, keys: list[str], episode: int) -> dict[str, Any]:
        return self._cached_file_columns(path, keys, episode, "declared in meta/info.json are missing")

    def _image_bytes(self, key: str, episode: int) -> pa.Array:
        """The PNG bytes of one episode's frames, read from the row groups that hold them only."""
        cached = self._images.get((key, episode))
        if cached is not None:
            self._images.move_to_end((key, episode))
            return cached
        path, start, stop = self._episode_rows(episode)
        try:
            parquet = pq.ParquetFile(path)
            if path not in self._row_groups:
                sizes = [parquet.metadata.row_group(g).num_rows for g in range(parquet.num_row_groups)]
                self._row_groups[path] = np.concatenate([[0], np.cumsum(sizes)])
            bounds = self._row_groups[path]
            groups = [g for g in range(len(bounds) - 1) if bounds[g] < stop and bounds[g + 1] > start]
            table = parquet.read_row_groups(groups, columns=[key])
        except (pa.ArrowException, OSError, KeyError) as exc:
            problem = f"episode {episode}: cannot read column {key!r}: {exc}"
            raise lfs_pointer_error(path, "parquet file") or DatasetError(path, problem) from exc
        column = table.column(key).combine_chunks()
        if not pa.types.is_struct(column.type) or column.type.get_field_index("bytes") < 0:
            raise DatasetError(path, f"column {key!r}: expected struct {{bytes, path}}, got {column.type}")
        cells = column.field("bytes").slice(start - int(bounds[groups[0]]), stop - start)
        self._images[(key, episode)] = cells
        while len(self._images) > 8:
            self._images.popitem(last=False)
        return cells

    def _episode_rows(self, episode: int) -> tuple[Path, int, int]:
        ep = self.episode(episode)
        if episode not in self._rows:
            self._check_data_file(ep.data_chunk_index, ep.data_file_index)
        start, stop = self._rows[episode]
        return self.data_file(episode), start, stop

    def verify_files(self) -> None:
        """Read every numeric column of every data file and the last frame of every video file.

        Catches what opening does not (it reads only footers and index columns): rows of the wrong
        length, and truncated or unreadable mp4 files. Images in parquet are not decoded.

        Raises:
            DatasetError: Naming the file and the episode.
        """
        numeric = [k for k, f in self.features.items() if f["dtype"] not in CAMERA_DTYPES]
        for episodes in self._by_file.values():
            self.read_columns(episodes[0].index, numeric)
        last: dict[tuple[str, int, int], EpisodeInfo] = {}
        for ep in self._episodes:
            for key, segment in ep.videos.items():
                where = (key, segment.chunk_index, segment.file_index)
                if where not in last or segment.from_timestamp > last[where].videos[key].from_timestamp:
                    last[where] = ep
        for (key, _, _), ep in sorted(last.items()):
            self.read_frames(key, ep.index, [ep.length - 1])

    def read_columns(self, episode: int, keys: list[str]) -> dict[str, np.ndarray]:
        """Read numeric features of a whole episode.

        Args:
            episode: Episode index.
            keys: Feature names (not cameras), e.g. ``["observation.state", "action", "task_index"]``.

        Returns:
            ``{key: array}``: (N, D) for vector features, (N,) for scalar ones (N = episode length).
        """
        for key in keys:
            if key not in self.features:
                raise KeyError(f"unknown feature {key!r}{did_you_mean(key, self.features)}")
            if self.features[key]["dtype"] in CAMERA_DTYPES:
                raise KeyError(f"{key!r} is a camera feature: use read_frames")
        path, start, stop = self._episode_rows(episode)
        columns = self._file_columns(path, list(keys), episode)
        return {k: np.array(v[start:stop]) for k, v in columns.items()}

    def read_frames(self, key: str, episode: int, frame_indices: np.ndarray | list[int]) -> np.ndarray:
        """Read camera frames of one episode.

        Args:
            key: A camera feature (``video`` or ``image`` dtype).
            episode: Episode index.
            frame_indices: Frame indices within the episode, shape (T,).

        Returns:
            uint8 array (T, H, W, 3), RGB.
        """
        if key not in self.camera_keys:
            raise KeyError(f"{key!r} is not a camera feature{did_you_mean(key, self.camera_keys)}")
        ep = self.episode(episode)
        frames = np.asarray(frame_indices, dtype=np.int64).reshape(-1)
        if frames.size and (frames.min() < 0 or frames.max() >= ep.length):
            raise IndexError(f"episode {episode} has {ep.length} frames; asked for frames {frames.tolist()}")
        height, width = self.features[key]["shape"][:2]
        if frames.size == 0:
            return np.zeros((0, height, width, 3), np.uint8)
        if self.features[key]["dtype"] == "video":
            segment = ep.videos[key]
            path = self.root / self.info["video_path"].format(
                video_key=key, chunk_index=segment.chunk_index, file_index=segment.file_index
            )
            times = segment.from_timestamp + frames / self.fps
            try:
                out = self._decoder.decode(path, times, tolerance_s=0.5 / self.fps)
            except DatasetError as exc:
                raise DatasetError(path, f"episode {episode}, {key}: {exc.message}") from exc
        else:
            path = self.data_file(episode)
            column = self._image_bytes(key, episode)
            images = []
            for f in frames:
                try:
                    images.append(decode_image(column[int(f)].as_py()))
                except DatasetError as exc:
                    raise DatasetError(
                        path, f"episode {episode}, frame {int(f)}, {key}: {exc.message}"
                    ) from exc
            out = np.stack(images)
        if out.shape[1:3] != (height, width):
            raise DatasetError(
                path,
                f"episode {episode}, {key}: frames are {out.shape[1:3]} (H, W), "
                f"meta/info.json says {(height, width)}",
            )
        return out
