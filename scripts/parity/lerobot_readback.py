"""Read a dataset with lerobot 0.4.4's ``LeRobotDataset`` and write what it gives (runs in the parity venv).

    DCVLA_PARITY_VENV/bin/python scripts/parity/lerobot_readback.py DATASET_ROOT OUT_DIR [--per-episode 3]

For the first, middle and last frame of every episode (``--per-episode``: how many, evenly spaced) it writes
``OUT_DIR/frames.npz`` (``{pick}/{key}``: each camera as uint8 ``(H, W, 3)``, each numeric feature as
float64) and ``OUT_DIR/picks.json`` (the dataset's episode and frame count, fps, camera and numeric keys,
and per pick its global index, episode, frame index and task string), so that
``tests/data/test_lerobot_readback.py`` compares them with what dcvla reads. Nothing here imports dcvla:
this is lerobot's own reading of the files (its metadata, its parquet loading, its video decoding with the
``pyav`` backend, its task lookup).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # a local dataset: nothing may come from the Hub

import numpy as np
import torch

BOOKKEEPING = {"timestamp", "frame_index", "episode_index", "index", "task_index"}


def _picks(episode_of_row: np.ndarray, per_episode: int) -> list[int]:
    """Global row indices: ``per_episode`` evenly spaced rows of each episode (first and last included)."""
    out: list[int] = []
    for episode in np.unique(episode_of_row):
        rows = np.flatnonzero(episode_of_row == episode)
        spaced = np.linspace(0, len(rows) - 1, min(per_episode, len(rows))).round().astype(int)
        out.extend(int(rows[i]) for i in sorted(set(spaced.tolist())))
    return out


def _uint8_image(value: torch.Tensor) -> np.ndarray:
    """Lerobot's float ``(3, H, W)`` in [0, 1] as uint8 ``(H, W, 3)`` (it reads images as uint8 / 255)."""
    return (value.float() * 255.0).round().clamp(0, 255).to(torch.uint8).permute(1, 2, 0).numpy()


def main() -> None:
    """Parse the arguments, read the dataset with lerobot and write the picks."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", type=Path, help="the dataset directory (LeRobot v3.0)")
    parser.add_argument("out", type=Path, help="where frames.npz and picks.json go")
    parser.add_argument("--per-episode", type=int, default=3, help="frames read per episode")
    args = parser.parse_args()

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(repo_id=f"local/{args.root.name}", root=args.root, video_backend="pyav")
    cameras = list(dataset.meta.camera_keys)
    numeric = [
        key
        for key, feature in dataset.meta.features.items()
        if key not in BOOKKEEPING and key not in cameras and feature["dtype"] not in ("string",)
    ]
    episode_of_row = np.asarray(dataset.hf_dataset["episode_index"]).reshape(-1)
    arrays: dict[str, np.ndarray] = {}
    picks = []
    for n, row in enumerate(_picks(episode_of_row, args.per_episode)):
        item = dataset[row]
        for key in cameras:
            arrays[f"{n}/{key}"] = _uint8_image(item[key])
        for key in numeric:
            arrays[f"{n}/{key}"] = np.asarray(item[key], dtype=np.float64).reshape(-1)
        picks.append(
            {
                "index": int(item["index"]),
                "episode": int(item["episode_index"]),
                "frame": int(item["frame_index"]),
                "task": str(item["task"]),
            }
        )
    args.out.mkdir(parents=True, exist_ok=True)
    np.savez(args.out / "frames.npz", **arrays)
    summary = {
        "episodes": int(dataset.meta.total_episodes),
        "frames": int(dataset.meta.total_frames),
        "fps": int(dataset.meta.fps),
        "cameras": cameras,
        "numeric": numeric,
        "picks": picks,
    }
    (args.out / "picks.json").write_text(json.dumps(summary, indent=2))
    print(f"[lerobot readback] {args.root}: {len(picks)} frames of {summary['episodes']} episodes")


if __name__ == "__main__":
    main()
