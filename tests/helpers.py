"""Helpers for tests: experiment files that train in seconds."""

from __future__ import annotations

from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]


def write_experiment(path: Path, datasets: tuple[Path, Path], **train: object) -> Path:
    """A tiny-backbone ``no_demo`` experiment file on ``datasets``; ``train`` overrides train fields."""
    robot, demo = datasets
    config = {
        "name": "tiny",
        "output_dir": str(path.parent / "outputs"),
        "backbone": {"type": "gr00t_n15", "size": "tiny", "tune_llm": True},
        "method": {"type": "no_demo"},
        "data": {"dataset": str(robot), "demo_dataset": str(demo), "num_workers": 0},
        "train": {
            "steps": 12,
            "batch_size": 4,
            "lr": 1e-3,
            "warmup_steps": 2,
            "log_every": 1,
            "checkpoint_every": 4,
            "device": "cpu",
            **train,
        },
    }
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path
