"""``dcvla data info PATH``: a JSON-serializable summary of a LeRobot v3.0 or GR00T v2 dataset."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from framework.data.dataset import open_dataset


def dataset_summary(path: str | Path) -> dict[str, Any]:
    """Summarize a dataset (metadata, checked against the data files).

    The dataset's files are checked first, so that a damaged file is reported here rather than in the
    middle of training: a LeRobot v3.0 dataset's numeric columns are read and the last frame of each video
    file is decoded (:meth:`~framework.data.lerobot_v3.LeRobotV3Dataset.verify_files`); a GR00T v2
    dataset's numeric columns are read and each episode's mp4 of each camera is checked to exist, to have
    a frame at every row's timestamp and to decode
    (:meth:`~framework.data.gr00t_v2.Gr00tV2Dataset.verify_files`).

    Args:
        path: Dataset root.

    Returns:
        ``{"root", "codebase_version", "robot_type", "fps", "episodes", "frames", "tasks",
        "features": {key: {"dtype", "shape", "names"}}, "cameras", "has_calibration",
        "has_pairing", "episode_lengths"}``.

    Raises:
        DatasetError: The dataset is missing or malformed.
    """
    ds = open_dataset(path)
    ds.verify_files()
    meta = ds.root / "meta"
    return {
        "root": str(ds.root),
        "codebase_version": ds.codebase_version,
        "robot_type": ds.robot_type,
        "fps": ds.fps,
        "episodes": ds.num_episodes,
        "frames": ds.num_frames,
        "tasks": ds.tasks,
        "features": {
            key: {"dtype": f["dtype"], "shape": list(f["shape"]), "names": f.get("names")}
            for key, f in ds.features.items()
        },
        "cameras": ds.camera_keys,
        "trace_columns": [
            k for k in ds.features if k.startswith(("observation.trace.", "observation.trace_valid."))
        ],
        "has_calibration": (meta / "cameras.json").is_file(),
        "has_pairing": (meta / "pairing.json").is_file(),
        "episode_lengths": [e.length for e in ds.episodes],
    }


def collection_summary(path: str | Path) -> dict[str, Any]:
    """Summarize a dataset, or every dataset under a directory of datasets (e.g. a generated benchmark).

    Args:
        path: A dataset root (holds ``meta/info.json``) or a directory with datasets up to 3 levels below.

    Returns:
        :func:`dataset_summary` for a dataset; otherwise ``{"root", "datasets": {relative path: summary},
        "manifest": the directory's benchmark.json or None}``.

    Raises:
        DatasetError: ``path`` is neither a dataset nor a directory holding one.
    """
    from framework.core.errors import DatasetError

    root = Path(path)
    if (root / "meta" / "info.json").is_file() or not root.is_dir():
        return dataset_summary(root)
    found = sorted(
        p.parent.parent
        for pattern in ("*/meta/info.json", "*/*/meta/info.json", "*/*/*/meta/info.json")
        for p in root.glob(pattern)
        if not any(part.startswith(".") for part in p.relative_to(root).parts)
    )
    if not found:
        raise DatasetError(root, "no meta/info.json here nor in the directories below: not a dataset")
    manifest = root / "benchmark.json"
    return {
        "root": str(root),
        "datasets": {d.relative_to(root).as_posix(): dataset_summary(d) for d in found},
        "manifest": json.loads(manifest.read_text()) if manifest.is_file() else None,
    }
