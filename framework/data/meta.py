"""LeRobotDataset v3.0 metadata: constants, episode records and the parsers of ``meta/``.

Every parser validates what it reads and raises :class:`~framework.core.errors.DatasetError` naming the file
(and the key or episode) on malformed input.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from framework.core.errors import DatasetError
from framework.data.lfs import lfs_pointer_error
from framework.data.stats import Stats, stats_from_json

CODEBASE_VERSION = "v3.0"  # the only version this reader accepts
INFO_PATH = "meta/info.json"  # dataset description
TASKS_PATH = "meta/tasks.parquet"  # task strings
STATS_PATH = "meta/stats.json"  # aggregated statistics
EPISODES_GLOB = "meta/episodes/chunk-*/file-*.parquet"  # episode metadata files
CAMERA_DTYPES = ("video", "image")  # feature dtypes that hold camera frames
_REQUIRED_INFO = ("codebase_version", "fps", "features", "data_path", "total_episodes", "total_frames")
_EPISODE_COLUMNS = (
    "episode_index",
    "length",
    "data/chunk_index",
    "data/file_index",
    "dataset_from_index",
    "dataset_to_index",
)
_VIDEO_FIELDS = ("chunk_index", "file_index", "from_timestamp", "to_timestamp")


@dataclass(frozen=True)
class VideoSegment:
    """Where one episode of one camera lies in an mp4 file."""

    chunk_index: int  # chunk of the mp4 file
    file_index: int  # file within the chunk
    from_timestamp: float  # presentation time of the episode's first frame, seconds
    to_timestamp: float  # end of the episode in the file, seconds


@dataclass(frozen=True)
class EpisodeInfo:
    """One row of ``meta/episodes``."""

    index: int  # episode_index
    length: int  # frames in the episode
    tasks: tuple[str, ...]  # task strings used in the episode
    data_chunk_index: int  # chunk of the data parquet file holding its frames
    data_file_index: int  # file within the chunk
    dataset_from_index: int  # global `index` of its first frame
    dataset_to_index: int  # global `index` one past its last frame
    videos: dict[str, VideoSegment] = field(default_factory=dict)  # camera key -> segment


def camera_image_size(feature: dict[str, Any]) -> tuple[int, int] | None:
    """``(H, W)`` of a camera feature of ``info.json`` from its ``shape`` and ``names`` (None: not stated).

    ``names`` default to ``["height", "width", "channels"]``, the layout lerobot writes.
    """
    shape = list(feature.get("shape", []))
    names = feature.get("names") or ["height", "width", "channels"]
    try:
        return int(shape[names.index("height")]), int(shape[names.index("width")])
    except (ValueError, IndexError, TypeError):
        return None


def column_to_numpy(column: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """Convert a numeric parquet column to numpy.

    Args:
        column: A primitive column (N,) or a (fixed-size) list column of equal-length lists.

    Returns:
        array (N,) for primitives, (N, D) for lists, in the column's value type.
    """
    if isinstance(column, pa.ChunkedArray):
        column = column.combine_chunks()
    if pa.types.is_fixed_size_list(column.type):
        width = column.type.list_size
        values = column.flatten().to_numpy(zero_copy_only=False)
        return values.reshape(len(column), width)
    if pa.types.is_list(column.type) or pa.types.is_large_list(column.type):
        rows = column.to_pylist()
        return np.asarray(rows)
    return column.to_numpy(zero_copy_only=False)


NUMERIC_DTYPES = (
    "bool",
    "int8",
    "int16",
    "int32",
    "int64",
    "uint8",
    "uint16",
    "uint32",
    "uint64",
    "float16",
    "float32",
    "float64",
)  # feature dtypes whose columns must be numeric


def _numeric(arrow_type: pa.DataType) -> bool:
    return (
        pa.types.is_integer(arrow_type) or pa.types.is_floating(arrow_type) or pa.types.is_boolean(arrow_type)
    )


def schema_problem(feature: dict, arrow_type: pa.DataType) -> str | None:
    """Why a parquet column of ``arrow_type`` cannot hold ``feature`` (an ``info.json`` entry), or None.

    Numeric features need a numeric column, or (nested) lists of numbers, with the declared length when
    the list has a fixed size; ``image`` features need a struct with a ``bytes`` field. Other dtypes
    (e.g. strings) are not checked.
    """
    dtype, shape = feature["dtype"], list(feature["shape"])
    declared = f"meta/info.json declares {dtype} {shape}"
    if dtype == "image":
        if not pa.types.is_struct(arrow_type) or arrow_type.get_field_index("bytes") < 0:
            return f"expected a struct {{bytes, path}} column, got {arrow_type} ({declared})"
        return None
    if dtype not in NUMERIC_DTYPES:
        return None
    inner, depth = arrow_type, 0
    while pa.types.is_list(inner) or pa.types.is_large_list(inner) or pa.types.is_fixed_size_list(inner):
        if pa.types.is_fixed_size_list(inner) and depth < len(shape) and inner.list_size != shape[depth]:
            return f"lists of {inner.list_size} values, got type {arrow_type} ({declared})"
        inner, depth = inner.value_type, depth + 1
    if not _numeric(inner):
        return f"holds {inner} values, not numbers (column type {arrow_type}; {declared})"
    if depth > len(shape) or (depth == 0 and shape != [1]):
        return f"column type {arrow_type} does not have the declared shape ({declared})"
    return None


def checked_values(
    path: Path, key: str, feature: dict | None, column: pa.ChunkedArray, where: str = ""
) -> np.ndarray:
    """:func:`column_to_numpy` of a column, checked against its ``info.json`` feature.

    Args:
        path: The parquet file (named in errors).
        key: The column name.
        feature: Its ``meta/info.json`` entry (None: not declared, only converted).
        column: The column.
        where: Prefix for error messages, e.g. ``"episode 3: "``.

    Returns:
        array (N,) or (N, *shape).

    Raises:
        DatasetError: Ragged lists, non-numeric values or a shape other than the declared one.
    """
    problem = None if feature is None else schema_problem(feature, column.type)
    if problem is None:
        try:
            values = column_to_numpy(column)
        except (ValueError, pa.ArrowException) as exc:
            raise DatasetError(path, f"{where}column {key!r}: cannot convert to an array ({exc})") from exc
        if feature is not None and feature["dtype"] in NUMERIC_DTYPES:
            shape = tuple(feature["shape"])
            if values.shape[1:] != shape and not (shape == (1,) and values.ndim == 1):
                problem = f"rows have shape {values.shape[1:]}, meta/info.json declares {list(shape)}"
            elif values.dtype.kind not in "biuf":
                problem = f"holds {values.dtype} values, not numbers"
        if problem is None:
            return values
    raise DatasetError(path, f"{where}column {key!r}: {problem}")


def check_schema(path: Path, schema: pa.Schema, features: dict[str, dict], require_all: bool = True) -> None:
    """Check that a data file has a column of a fitting type for every declared non-video feature.

    Args:
        path: The parquet file (named in errors).
        schema: Its arrow schema.
        features: ``meta/info.json`` features to look for (video features are skipped).
        require_all: A declared column that is absent is an error (otherwise only present ones are
            checked, and an absent one is reported when it is read).

    Raises:
        DatasetError: A declared column is missing or of a type that cannot hold the feature.
    """
    wanted = {k: f for k, f in features.items() if f["dtype"] != "video"}
    absent = [k for k in wanted if k not in schema.names]
    if absent and require_all:
        raise DatasetError(path, f"column(s) {absent} declared in meta/info.json are missing")
    for key, feature in wanted.items():
        if key not in schema.names:
            continue
        problem = schema_problem(feature, schema.field(key).type)
        if problem is not None:
            raise DatasetError(path, f"column {key!r}: {problem}")


def read_json(path: Path) -> Any:
    """Parse a JSON file; a missing or malformed file raises DatasetError naming it."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise DatasetError(path, "file is missing") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise lfs_pointer_error(path, "JSON file") or DatasetError(path, f"malformed JSON: {exc}") from exc


def read_parquet(path: Path, columns: list[str] | None = None) -> pa.Table:
    """Read (some columns of) a parquet file; a missing or corrupt file raises DatasetError naming it."""
    try:
        return pq.read_table(path, columns=columns)
    except FileNotFoundError as exc:
        raise DatasetError(path, "parquet file is missing") from exc
    except (pa.ArrowException, OSError) as exc:
        raise parquet_error(path, exc) from exc


def parquet_error(path: Path, exc: Exception) -> DatasetError:
    """The error for a parquet file pyarrow could not read: a Git LFS pointer, else truncated or corrupt."""
    return lfs_pointer_error(path, "parquet file") or DatasetError(
        path, f"cannot read parquet file (truncated or corrupt?): {exc}"
    )


def load_info(root: Path, versions: tuple[str, ...] = (CODEBASE_VERSION,)) -> dict:
    """Read and validate ``meta/info.json``.

    Args:
        root: Dataset directory.
        versions: The accepted ``codebase_version`` values.

    Returns:
        The parsed info dict.
    """
    path = root / INFO_PATH
    info = read_json(path)
    if not isinstance(info, dict):
        raise DatasetError(path, "expected a JSON object")
    for key in _REQUIRED_INFO:
        if key not in info:
            raise DatasetError(path, f"missing key {key!r} (required by LeRobotDataset {versions[0]})")
    if info["codebase_version"] not in versions:
        expected = " or ".join(repr(v) for v in versions)
        raise DatasetError(path, f"codebase_version is {info['codebase_version']!r}; expected {expected}")
    if not isinstance(info["fps"], int | float) or info["fps"] <= 0:
        raise DatasetError(path, f"fps must be a positive number, got {info['fps']!r}")
    if not isinstance(info["features"], dict) or not info["features"]:
        raise DatasetError(path, "features must be a non-empty object")
    for key, feature in info["features"].items():
        if not isinstance(feature, dict) or "dtype" not in feature or "shape" not in feature:
            raise DatasetError(path, f"features.{key}: expected an object with 'dtype' and 'shape'")
        if not isinstance(feature["dtype"], str):
            raise DatasetError(path, f"features.{key}.dtype: expected a string, got {feature['dtype']!r}")
        shape = feature["shape"]
        if not isinstance(shape, list) or not all(isinstance(s, int) and s > 0 for s in shape):
            raise DatasetError(path, f"features.{key}.shape: expected a list of positive ints, got {shape}")
        if feature["dtype"] in CAMERA_DTYPES and (len(shape) != 3 or shape[2] != 3):
            raise DatasetError(path, f"features.{key}.shape: expected [height, width, 3], got {shape}")
    if any(f["dtype"] == "video" for f in info["features"].values()) and not info.get("video_path"):
        raise DatasetError(path, "video features are declared but video_path is missing")
    return info


def load_tasks(root: Path) -> list[str]:
    """Read ``meta/tasks.parquet``.

    Args:
        root: Dataset directory.

    Returns:
        Task strings by task_index.
    """
    path = root / TASKS_PATH
    table = read_parquet(path)
    names = table.column_names
    text_col = next((c for c in ("__index_level_0__", "task") if c in names), None)
    if text_col is None or "task_index" not in names:
        raise DatasetError(
            path, f"expected columns 'task_index' and '__index_level_0__' (or 'task'), got {names}"
        )
    indices = column_to_numpy(table.column("task_index")).astype(np.int64)
    texts = table.column(text_col).to_pylist()
    if sorted(indices.tolist()) != list(range(len(indices))):
        raise DatasetError(path, f"task_index values must be 0..{len(indices) - 1}, got {indices.tolist()}")
    tasks = [""] * len(indices)
    for i, text in zip(indices, texts, strict=True):
        tasks[int(i)] = str(text)
    return tasks


def load_episodes(root: Path, video_keys: list[str]) -> tuple[list[EpisodeInfo], dict[int, Path]]:
    """Read every ``meta/episodes`` file (without the stats columns).

    Args:
        root: Dataset directory.
        video_keys: Video features whose segment columns must be present.

    Returns:
        Episodes sorted by index, and the metadata file of each episode.
    """
    files = sorted(root.glob(EPISODES_GLOB))
    if not files:
        raise DatasetError(root / "meta/episodes", "no episode metadata files (chunk-*/file-*.parquet)")
    needed = list(_EPISODE_COLUMNS)
    for key in video_keys:
        needed += [f"videos/{key}/{name}" for name in _VIDEO_FIELDS]
    episodes: dict[int, EpisodeInfo] = {}
    where: dict[int, Path] = {}
    for path in files:
        try:
            names = pq.read_schema(path).names
        except (pa.ArrowException, OSError) as exc:
            raise parquet_error(path, exc) from exc
        missing = [c for c in needed if c not in names]
        if missing:
            raise DatasetError(path, f"missing episode columns {missing}")
        columns = needed + (["tasks"] if "tasks" in names else [])
        rows = read_parquet(path, columns).to_pylist()
        for row in rows:
            index = int(row["episode_index"])
            videos = {
                key: VideoSegment(
                    chunk_index=int(row[f"videos/{key}/chunk_index"]),
                    file_index=int(row[f"videos/{key}/file_index"]),
                    from_timestamp=float(row[f"videos/{key}/from_timestamp"]),
                    to_timestamp=float(row[f"videos/{key}/to_timestamp"]),
                )
                for key in video_keys
            }
            episode = EpisodeInfo(
                index=index,
                length=int(row["length"]),
                tasks=tuple(row.get("tasks") or ()),
                data_chunk_index=int(row["data/chunk_index"]),
                data_file_index=int(row["data/file_index"]),
                dataset_from_index=int(row["dataset_from_index"]),
                dataset_to_index=int(row["dataset_to_index"]),
                videos=videos,
            )
            if index in episodes:
                raise DatasetError(path, f"episode {index} is listed twice")
            span = episode.dataset_to_index - episode.dataset_from_index
            if episode.length != span:
                raise DatasetError(
                    path,
                    f"episode {index}: length {episode.length} but dataset_from_index.."
                    f"dataset_to_index spans {span} frames",
                )
            episodes[index] = episode
            where[index] = path
    ordered = [episodes[i] for i in sorted(episodes)]
    if [e.index for e in ordered] != list(range(len(ordered))):
        raise DatasetError(files[0].parent.parent, f"episode indices must be 0..{len(ordered) - 1}")
    return ordered, where


def check_totals(root: Path, info: dict, episodes: list[EpisodeInfo]) -> None:
    """Check ``total_episodes``/``total_frames`` of ``info.json`` against the episode rows."""
    path = root / INFO_PATH
    if info["total_episodes"] != len(episodes):
        raise DatasetError(
            path,
            f"total_episodes is {info['total_episodes']} but meta/episodes lists {len(episodes)} episodes",
        )
    frames = sum(e.length for e in episodes)
    if info["total_frames"] != frames:
        raise DatasetError(
            path, f"total_frames is {info['total_frames']} but the episode lengths sum to {frames}"
        )


def load_stats(root: Path) -> dict[str, Stats]:
    """Read ``meta/stats.json`` (``{}`` when absent)."""
    path = root / STATS_PATH
    if not path.exists():
        return {}
    data = read_json(path)
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise DatasetError(path, "expected {feature: {stat: list}}")
    return stats_from_json(data)


def write_tasks(path: Path, tasks: list[str]) -> None:
    """Write ``meta/tasks.parquet`` as pandas would: the task string is the index ``__index_level_0__``.

    Args:
        path: The file to write.
        tasks: Task strings by task_index.
    """
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": "__index_level_0__",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    schema = pa.schema(
        [("task_index", pa.int64()), ("__index_level_0__", pa.large_string())],
        metadata={"pandas": json.dumps(pandas_meta)},
    )
    table = pa.table({"task_index": list(range(len(tasks))), "__index_level_0__": list(tasks)}, schema=schema)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
