"""The metadata accessors every dataset reader shares (LeRobot v3.0 and GR00T LeRobot v2).

A reader sets ``root``, ``info`` (``meta/info.json``), ``_episodes`` (``EpisodeInfo`` by index),
``_tasks`` (task strings by ``task_index``), ``_files`` (an empty ``OrderedDict``) and
``max_cached_files``; the camera lists read the stored features of ``info.json``, and
:meth:`EpisodicDataset._cached_file_columns` is the per-file column cache both readers use.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from framework.core.errors import DatasetError
from framework.data.meta import (
    CAMERA_DTYPES,
    EpisodeInfo,
    checked_values,
    parquet_error,
    read_json,
    read_parquet,
)


class EpisodicDataset:
    """Shared read-only metadata of a dataset of episodes."""

    root: Path
    info: dict[str, Any]
    _episodes: list[EpisodeInfo]
    _tasks: list[str]
    _files: OrderedDict[Path, dict[str, Any]]  # decoded columns per data file, least recently used first
    max_cached_files: int

    @property
    def codebase_version(self) -> str:
        """The format version of ``meta/info.json``."""
        return self.info["codebase_version"]

    @property
    def fps(self) -> int:
        """Frames per second."""
        return int(self.info["fps"])

    @property
    def robot_type(self) -> str | None:
        """The embodiment name recorded by the writer (may be None)."""
        return self.info.get("robot_type")

    def _stored_of(self, dtypes: tuple[str, ...]) -> list[str]:
        return [k for k, f in self.info["features"].items() if f["dtype"] in dtypes]

    @property
    def video_keys(self) -> list[str]:
        """Camera features stored as mp4."""
        return self._stored_of(("video",))

    @property
    def image_keys(self) -> list[str]:
        """Camera features stored as PNG in the data parquet."""
        return self._stored_of(("image",))

    @property
    def camera_keys(self) -> list[str]:
        """All camera features (video and image) under their stored keys, in ``info.json`` order."""
        return self._stored_of(tuple(CAMERA_DTYPES))

    @property
    def num_episodes(self) -> int:
        """Number of episodes."""
        return len(self._episodes)

    @property
    def num_frames(self) -> int:
        """Number of frames over all episodes."""
        return int(self.info["total_frames"])

    @property
    def episodes(self) -> list[EpisodeInfo]:
        """Episode metadata, by episode index."""
        return list(self._episodes)

    @property
    def tasks(self) -> list[str]:
        """Task strings, by task_index."""
        return list(self._tasks)

    def episode(self, index: int) -> EpisodeInfo:
        """Metadata of one episode."""
        if not 0 <= index < len(self._episodes):
            raise IndexError(f"episode {index} out of range (dataset has {len(self._episodes)})")
        return self._episodes[index]

    def read_meta_json(self, name: str) -> Any | None:
        """A JSON file of ``meta/`` (e.g. ``pairing.json``), or None."""
        path = self.root / "meta" / name
        return read_json(path) if path.exists() else None

    def _cached_file_columns(
        self, path: Path, keys: list[str], episode: int, missing_message: str
    ) -> dict[str, Any]:
        """Stored columns ``keys`` of data file ``path``, each decoded and checked once.

        The decoded columns of the last ``max_cached_files`` files are kept (least recently used out).

        Args:
            path: A data parquet file.
            keys: Its columns to return.
            episode: The episode being read (named in errors).
            missing_message: Rest of the error message on missing columns, after their names.

        Raises:
            DatasetError: A column is missing from the file, or its values do not match its feature.
        """
        cached = self._files.get(path)
        if cached is None:
            cached = self._files[path] = {}
            while len(self._files) > self.max_cached_files:
                self._files.popitem(last=False)
        self._files.move_to_end(path)
        missing = [k for k in keys if k not in cached]
        if missing:
            try:
                names = pq.read_schema(path).names if path.exists() else []
            except (pa.ArrowException, OSError) as exc:
                raise parquet_error(path, exc) from exc
            absent = [k for k in missing if k not in names]
            if absent and names:
                raise DatasetError(path, f"column(s) {absent} {missing_message}")
            table = read_parquet(path, missing)
            for key in missing:
                feature = self.info["features"].get(key)
                cached[key] = checked_values(path, key, feature, table.column(key), f"episode {episode}: ")
        return {k: cached[k] for k in keys}
