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


def build_tiny_policy(datasets, tmp_path: Path, method: dict, cache: bool = True, picks=(0, 0.5, 1.0)):
    """A tiny-backbone policy for ``method`` on ``datasets`` and one collated batch of its samples.

    Args:
        datasets: ``(robot_root, demo_root)``.
        tmp_path: Where the demo-feature cache goes.
        method: The ``method:`` section (``type`` and fields).
        cache: ``data.cache_demo_features``.
        picks: Samples of the batch, as fractions of the sample count (0: first, 1: last).

    Returns:
        ``(policy, batch, training_data)``.
    """
    import torch

    from framework.config.loader import resolve
    from framework.data.loader import collate
    from framework.policy import build_policy
    from framework.training.data import build_training_data

    robot, demo = datasets
    raw = {
        "name": f"tiny_{method['type']}",
        "backbone": {"type": "gr00t_n15", "size": "tiny", "tune_llm": True},
        "method": method,
        "data": {
            "dataset": str(robot),
            "demo_dataset": str(demo),
            "num_workers": 0,
            "cache_demo_features": cache,
            "demo_cache_dir": str(tmp_path / "cache"),
        },
        "train": {"steps": 1, "batch_size": 2, "warmup_steps": 0},
    }
    config = resolve(raw, source=f"<tiny {method['type']}>")
    torch.manual_seed(0)
    data = build_training_data(config)
    policy = build_policy(config, action_dim=data.action_dim)
    samples = data.attach_method(policy.method)
    last = len(samples) - 1
    batch = collate([samples[round(p * last) if isinstance(p, float) else p] for p in picks])
    return policy, batch, data
