"""``dcvla data info PATH``: a JSON-serializable summary of a LeRobot v3.0 dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from framework.data.lerobot_v3 import LeRobotV3Dataset


def dataset_summary(path: str | Path) -> dict[str, Any]:
    """Summarize a dataset (metadata, checked against the data files; no frame is decoded).

    Args:
        path: Dataset root.

    Returns:
        ``{"root", "codebase_version", "robot_type", "fps", "episodes", "frames", "tasks",
        "features": {key: {"dtype", "shape", "names"}}, "cameras", "has_calibration",
        "has_pairing", "episode_lengths"}``.

    Raises:
        DatasetError: The dataset is missing or malformed.
    """
    ds = LeRobotV3Dataset(path)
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
        "has_calibration": (meta / "cameras.json").is_file(),
        "has_pairing": (meta / "pairing.json").is_file(),
        "episode_lengths": [e.length for e in ds.episodes],
    }
