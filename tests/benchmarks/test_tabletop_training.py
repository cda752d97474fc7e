"""Training on the simulated benchmark: ``data.benchmark`` (tabletop) generates it on first use, and
SeeTraceAct trains on its Panda episodes with GR1 (cross-embodiment) and Panda (same-embodiment) demos
and its trace labels."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from framework.cli import main


def _experiment(tmp_path: Path, demo_set: str) -> Path:
    root = tmp_path / "tabletop"
    config = {
        "name": f"tabletop_{demo_set}",
        "output_dir": str(tmp_path / "outputs"),
        "backbone": {"type": "gr00t_n15", "size": "tiny", "tune_llm": True},
        "method": {
            "type": "seetraceact",
            "encoder_size": "tiny",
            "num_frames": 4,
            "trace_cameras": ["front", "side"],
        },
        "data": {
            "dataset": str(root / "robot"),
            "demo_dataset": str(root / demo_set),
            "benchmark": {
                "type": "tabletop",
                "split": None,
                "tasks": ["press_button"],
                "episodes": 2,
                "eval_seeds": 0,
                "image_size": 32,
                "vcodec": "h264",
            },
            "cameras": [f"observation.images.{c}" for c in ("front", "side", "wrist")],
            "num_workers": 0,
        },
        "train": {
            "steps": 3,
            "batch_size": 4,
            "warmup_steps": 1,
            "log_every": 1,
            "checkpoint_every": 3,
            "device": "cpu",
        },
    }
    path = tmp_path / f"{demo_set}.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


def test_seetraceact_trains_on_the_generated_benchmark(tmp_path: Path) -> None:
    pytest.importorskip("robosuite")
    for demo_set in ("demos_gr1", "demos_panda"):
        assert main(["train", str(_experiment(tmp_path, demo_set)), "--no-progress"]) == 0
        rows = [
            json.loads(line)
            for line in (tmp_path / "outputs" / f"tabletop_{demo_set}" / "metrics.jsonl").open()
        ]
        assert len(rows) == 3
        for key in ("loss/act", "loss/trace_reg", "loss/trace_valid"):
            assert all(key in row and row[key] == row[key] for row in rows), key
    manifest = json.loads((tmp_path / "tabletop" / "benchmark.json").read_text())
    assert manifest["episodes"]["robot"] == 2  # generated once, reused by the second run
