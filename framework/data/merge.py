"""Merge several datasets into one LeRobot v3.0 dataset (``dcvla data merge``).

RoboCasa's public data is one GR00T LeRobot v2 dataset per task; training reads one dataset, so a split's
seen tasks are merged. :func:`merge_datasets` reads every source through :func:`open_dataset` (v3.0 or
GR00T v2.x) and writes every episode (or the first N per source), in source order, with
:class:`LeRobotV3Writer` (videos re-encoded, statistics recomputed, tasks merged).

What is written:

- the sources' features, which must agree (same keys, dtypes, shapes, fps, cameras, robot_type); the
  bookkeeping columns (timestamp, frame_index, episode_index, index, task_index) are rewritten by the
  writer and ``annotation.*`` columns are dropped (they index the source's task table); each episode's
  instruction (its ``task_index`` column, see :mod:`framework.data.gr00t_v2`) becomes its task;
- the ``state.<name>`` / ``action.<name>`` slices of v2 sources (``meta/modality.json``) as their own
  columns, for the slices every source has;
- ``meta/merge.json``: ``{"sources": [{"root", "episodes"}], "episodes": [{"episode_index", "source",
  "source_episode"}]}`` (``source`` is the resolved source root);
- with ``pair_with`` (demo sources with ``meta/pairing.json``): ``meta/pairing.json`` in merged indices.
  Each demo source's ``paired_with`` names a robot source by directory name; ``pair_with`` is the merged
  robot dataset, whose ``meta/merge.json`` maps (robot source name, source episode) to its merged episode.
  Pairs whose demo or robot episode was not merged (``episodes_per_source``) are dropped.

The writer builds the dataset in a hidden sibling of ``out`` and renames it at the end: an error leaves
nothing at ``out``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from framework.core.errors import DatasetError, InvalidInputError
from framework.data.dataset import Dataset, open_dataset
from framework.data.meta import CAMERA_DTYPES, read_json
from framework.data.samples import PAIRING_FILE
from framework.data.writer import DEFAULT_FEATURES, LeRobotV3Writer

MERGE_FILE = "merge.json"  # meta/ file of a merged dataset: where each episode came from
VCODECS = ("libsvtav1", "h264")  # --vcodec choices

__all__ = ["MERGE_FILE", "VCODECS", "merge_datasets"]


def _names(spec: dict) -> list | None:
    names = spec.get("names")
    if isinstance(names, dict):  # lerobot v2 sometimes nests {"motors": [...]}
        names = next(iter(names.values()), None)
    return list(names) if isinstance(names, list) else None


def _slice_keys(ds: Dataset) -> set[str]:
    modality = getattr(ds, "modality", None)
    return set(modality.slices) if modality is not None else set()


def _base_features(ds: Dataset) -> dict[str, dict]:
    """The features to carry over, without the writer's columns, annotations and modality slices."""
    slices = _slice_keys(ds)
    return {
        key: spec
        for key, spec in ds.features.items()
        if key not in DEFAULT_FEATURES and not key.startswith("annotation.") and key not in slices
    }


def _signature(spec: dict) -> tuple[str, list[int]]:
    dtype = "camera" if spec["dtype"] in CAMERA_DTYPES else spec["dtype"]
    return dtype, [int(s) for s in spec.get("shape", ())]


def _describe(spec: dict) -> str:
    return f"{spec['dtype']} {[int(s) for s in spec.get('shape', ())]}"


def _check_agree(first: Dataset, other: Dataset, keys: list[str], what: str) -> None:
    a, b = first.features, other.features
    for key in keys:
        if key not in b:
            raise DatasetError(other.root, f"{what} {key!r} of source {first.root} is missing here")
        if _signature(a[key]) != _signature(b[key]):
            raise DatasetError(
                other.root,
                f"{what} {key!r} is {_describe(b[key])} here but {_describe(a[key])} in source {first.root}",
            )


def _check_sources(sources: list[Dataset]) -> tuple[dict[str, dict], list[str]]:
    """Check that the sources agree; return the features to write and the slice keys among them."""
    first = sources[0]
    base = _base_features(first)
    slices = set.intersection(*(_slice_keys(ds) for ds in sources))
    for ds in sources[1:]:
        if ds.fps != first.fps:
            raise DatasetError(ds.root, f"fps is {ds.fps} here but {first.fps} in source {first.root}")
        extra = [k for k in _base_features(ds) if k not in base]
        if extra:
            raise DatasetError(ds.root, f"feature {extra[0]!r} is not in source {first.root}")
        _check_agree(first, ds, list(base), "feature")
        if ds.camera_keys != first.camera_keys:
            raise DatasetError(
                ds.root, f"cameras are {ds.camera_keys} here but {first.camera_keys} in source {first.root}"
            )
        _check_agree(first, ds, sorted(slices), "modality slice")
        if ds.robot_type != first.robot_type:
            raise DatasetError(
                ds.root,
                f"robot_type is {ds.robot_type!r} here but {first.robot_type!r} in source {first.root}",
            )
    features = {}
    for key, spec in [*base.items(), *((k, first.features[k]) for k in sorted(slices))]:
        dtype = "video" if spec["dtype"] in CAMERA_DTYPES else spec["dtype"]
        features[key] = {"dtype": dtype, "shape": [int(s) for s in spec["shape"]], "names": _names(spec)}
    return features, sorted(slices)


def _instruction(ds: Dataset, episode: int, task_index: np.ndarray) -> str:
    values = np.unique(np.asarray(task_index).reshape(-1))
    if len(values) != 1:
        raise DatasetError(
            ds.root,
            f"episode {episode}: the instruction column (task_index) takes {len(values)} values; "
            "one instruction per episode is expected",
        )
    index = int(values[0])
    if not 0 <= index < len(ds.tasks):
        raise DatasetError(ds.root, f"episode {episode}: task_index {index} is not in the task table")
    return ds.tasks[index]


def _robot_index(pair_with: Path) -> dict[tuple[str, int], int]:
    """``{(robot source directory name, source episode): merged episode}`` from a merge's merge.json."""
    path = pair_with / "meta" / MERGE_FILE
    if not path.is_file():
        raise InvalidInputError(
            f"{path}: missing; --pair-with must be a dataset written by `dcvla data merge`"
        )
    data = read_json(path)
    try:
        rows = [
            (Path(r["source"]), int(r["source_episode"]), int(r["episode_index"])) for r in data["episodes"]
        ]
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(
            path, f"expected {{'episodes': [{{episode_index, source, source_episode}}]}}: {exc}"
        ) from exc
    roots: dict[str, set[Path]] = {}
    index = {}
    for source, episode, merged in rows:
        roots.setdefault(source.name, set()).add(source)
        index[(source.name, episode)] = merged
    clashes = [name for name, paths in roots.items() if len(paths) > 1]
    if clashes:
        raise DatasetError(
            path, f"several robot sources are named {clashes[0]!r}; pairing by name is ambiguous"
        )
    return index


def _source_pairs(ds: Dataset) -> tuple[str, list[tuple[int, int]]]:
    path = ds.root / "meta" / PAIRING_FILE
    data = ds.read_meta_json(PAIRING_FILE)
    if data is None:
        raise InvalidInputError(
            f"{path}: missing; with --pair-with every source must be a paired demo dataset"
        )
    pairs = data.get("pairs") if isinstance(data, dict) else None
    paired_with = data.get("paired_with") if isinstance(data, dict) else None
    if (
        not isinstance(paired_with, str)
        or not isinstance(pairs, list)
        or not all(isinstance(p, list) and len(p) == 2 and all(isinstance(i, int) for i in p) for p in pairs)
    ):
        raise DatasetError(
            path, "expected {'paired_with': str, 'pairs': [[demo_episode, robot_episode], ...]}"
        )
    return Path(paired_with).name, [(d, r) for d, r in pairs]


def merge_datasets(
    sources: Sequence[str | Path],
    out: str | Path,
    episodes_per_source: int | None = None,
    vcodec: str = "libsvtav1",
    pair_with: str | Path | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Merge datasets into one new LeRobot v3.0 dataset (see the module docstring).

    Args:
        sources: Dataset roots (v3.0 or GR00T v2.x), merged in this order.
        out: The new dataset directory (must not exist).
        episodes_per_source: Take only the first N episodes of each source (None: all).
        vcodec: ``"libsvtav1"`` or ``"h264"`` for the re-encoded videos.
        pair_with: The merged robot dataset the (demo) sources pair with; writes ``meta/pairing.json``.
        log: Called with one line per source (progress), or None.

    Returns:
        ``{"out", "episodes", "frames", "tasks", "pairs"}`` (``pairs``: None without ``pair_with``).

    Raises:
        InvalidInputError: ``out`` exists, no sources, a bad option, or a source has ``meta/pairing.json``
            but no ``pair_with`` was given.
        DatasetError: A source is invalid or its features differ from the first source's (naming both and
            the feature), or the pairing cannot be mapped. Nothing is left at ``out``.
    """
    out = Path(out)
    if out.exists():
        raise InvalidInputError(f"{out}: already exists; choose a new directory")
    if not sources:
        raise InvalidInputError("data merge: give at least one source dataset")
    if vcodec not in VCODECS:
        raise InvalidInputError(f"--vcodec: expected one of {list(VCODECS)}, got {vcodec!r}")
    if episodes_per_source is not None and episodes_per_source < 1:
        raise InvalidInputError(
            f"--episodes-per-source: expected a positive integer, got {episodes_per_source}"
        )
    roots = [Path(s).resolve() for s in sources]
    if len(set(roots)) != len(roots):
        raise InvalidInputError(f"data merge: a source is given twice: {[str(s) for s in sources]}")
    datasets = [open_dataset(root) for root in roots]
    features, _ = _check_sources(datasets)
    robot_index = _robot_index(Path(pair_with)) if pair_with is not None else None
    source_pairs = [_source_pairs(ds) for ds in datasets] if robot_index is not None else None
    if robot_index is None:
        paired = [ds.root for ds in datasets if (ds.root / "meta" / PAIRING_FILE).exists()]
        if paired:
            raise InvalidInputError(
                f"{paired[0]}/meta/{PAIRING_FILE}: this demo source pairs with robot episodes; pass "
                "--pair-with MERGED_ROBOT_DIR (the robot sources merged with `dcvla data merge`)"
            )
    cameras = [k for k in features if features[k]["dtype"] == "video"]
    numeric = [k for k in features if k not in cameras]
    rows: list[dict[str, Any]] = []
    summary: list[dict[str, Any]] = []
    pairs: list[list[int]] = []
    tasks: set[str] = set()
    frames_total = 0
    with LeRobotV3Writer(out, datasets[0].fps, features, datasets[0].robot_type, vcodec=vcodec) as writer:
        for number, (root, ds) in enumerate(zip(roots, datasets, strict=True)):
            count = (
                ds.num_episodes if episodes_per_source is None else min(episodes_per_source, ds.num_episodes)
            )
            merged_of: dict[int, int] = {}
            for episode in range(count):
                length = ds.episode(episode).length
                columns = ds.read_columns(episode, [*numeric, "task_index"])
                task = _instruction(ds, episode, columns.pop("task_index"))
                for key in cameras:
                    columns[key] = ds.read_frames(key, episode, np.arange(length))
                index = writer.add_episode(columns, task=task)
                tasks.add(task)
                merged_of[episode] = index
                rows.append({"episode_index": index, "source": str(root), "source_episode": episode})
                frames_total += length
            summary.append({"root": str(root), "episodes": count})
            if source_pairs is not None and robot_index is not None:
                robot_name, source_list = source_pairs[number]
                if robot_name not in {name for name, _ in robot_index}:
                    raise DatasetError(
                        root / "meta" / PAIRING_FILE,
                        f"paired_with {robot_name!r} is not a source of --pair-with {pair_with}",
                    )
                for demo_ep, robot_ep in source_list:
                    robot_merged = robot_index.get((robot_name, robot_ep))
                    if demo_ep in merged_of and robot_merged is not None:
                        pairs.append([merged_of[demo_ep], robot_merged])
            if log is not None:
                log(f"[{number + 1}/{len(roots)}] {root}: {count} episode(s)")
        writer.write_meta_json(MERGE_FILE, {"sources": summary, "episodes": rows})
        if pair_with is not None:
            if not pairs:
                raise DatasetError(out, f"no pair maps onto the episodes of --pair-with {pair_with}")
            writer.write_meta_json(
                PAIRING_FILE, {"paired_with": Path(pair_with).name, "pairs": sorted(pairs)}
            )
    return {
        "out": str(out),
        "episodes": len(rows),
        "frames": frames_total,
        "tasks": len(tasks),
        "pairs": len(pairs) if pair_with is not None else None,
    }
