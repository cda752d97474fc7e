"""Helpers for the results tests: grid experiment files and hand-written evaluation summaries."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

LABELS = {
    "vid2robot": "Vid2Robot",
    "uniskill": "UniSkill",
    "seetraceact": "SeeTraceAct (Ours)",
    "category_balanced": "Category-balanced",
    "precision_sensitive": "Precision-sensitive",
    "same": "Same-emb demo",
    "cross": "Cross-emb demo",
}


def write_grid(tmp_path: Path, grid: dict[str, Any], table: dict[str, Any] | None, name: str = "tbl") -> Path:
    """A ``no_demo`` / tiny-backbone experiment file whose grid axes only relabel runs (nothing trains)."""
    config: dict[str, Any] = {
        "name": name,
        "output_dir": str(tmp_path / "outputs"),
        "backbone": {"type": "gr00t_n15", "size": "tiny"},
        "method": {"type": "no_demo"},
        "data": {
            "dataset": str(tmp_path / "nowhere" / "robot"),
            "benchmark": {"type": "tabletop", "split": "category_balanced"},
        },
        "grid": grid,
    }
    if table is not None:
        config["table"] = table
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


def write_summary(
    run_dir: Path,
    tasks: dict[str, tuple[int, int]],
    complete: bool = True,
    demos: str = "cross",
    splits: dict[str, str] | None = None,
    checkpoint_step: int = 150,
) -> Path:
    """``run_dir/eval/summary.json`` with ``{task: (successes, episodes)}``, in the evaluation's format.

    ``splits``: ``{task: "seen"}`` for held-out seeds of training tasks (the others are unseen).
    """
    entries = {
        task: {
            "split": (splits or {}).get(task, "unseen"),
            "episodes": episodes,
            "successes": successes,
            "success_rate": successes / episodes if episodes else 0.0,
            "failures": {"timeout": episodes - successes} if episodes > successes else {},
        }
        for task, (successes, episodes) in tasks.items()
    }
    summary = {
        "run_dir": str(run_dir),
        "checkpoint_step": checkpoint_step,
        "demos": demos,
        "complete": complete,
        "settings": {"executed_steps": 8},
        "episodes": sum(e["episodes"] for e in entries.values()),
        "successes": sum(e["successes"] for e in entries.values()),
        "tasks": entries,
    }
    path = run_dir / "eval" / "summary.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2))
    return path


def run_dir(tmp_path: Path, name: str, labels: str) -> Path:
    """The run directory of grid point ``labels`` (``axis=label,...``) of experiment ``name``."""
    return tmp_path / "outputs" / name / labels


MAIN_GRID = {
    "method": {"description": ["vid2robot", "seetraceact"]},
    "split": {"data.benchmark.split": ["category_balanced", "precision_sensitive"]},
    "demos": {"data.benchmark.demos": ["same", "cross"]},
}
MAIN_TABLE = {
    "kind": "main",
    "rows": "method",
    "columns": ["split", "demos"],
    "labels": LABELS,
    "ours": "seetraceact",
    "title": "Unseen tasks",
}
# (method, split, demos) -> ({task: (successes, episodes)}, complete); absent: not evaluated
MAIN_RESULTS = {
    ("vid2robot", "category_balanced", "same"): ({"pick_cup": (2, 10), "push_can": (4, 10)}, True),
    ("vid2robot", "precision_sensitive", "same"): ({"pick_block": (5, 10), "press_button": (5, 10)}, False),
    ("vid2robot", "precision_sensitive", "cross"): ({"pick_block": (1, 10), "press_button": (1, 10)}, True),
    ("seetraceact", "category_balanced", "same"): ({"pick_cup": (5, 10), "push_can": (4, 10)}, True),
    ("seetraceact", "category_balanced", "cross"): ({"pick_cup": (3, 10), "push_can": (3, 10)}, True),
    ("seetraceact", "precision_sensitive", "same"): ({"pick_block": (4, 10), "press_button": (4, 10)}, True),
    ("seetraceact", "precision_sensitive", "cross"): ({"pick_block": (2, 10), "press_button": (0, 10)}, True),
}
MISSING = "tbl/method=vid2robot,split=category_balanced,demos=cross"
PARTIAL = "tbl/method=vid2robot,split=precision_sensitive,demos=same"


def main_experiment(tmp_path: Path) -> Path:
    path = write_grid(tmp_path, MAIN_GRID, MAIN_TABLE)
    for (method, split, demos), (tasks, complete) in MAIN_RESULTS.items():
        write_summary(
            run_dir(tmp_path, "tbl", f"method={method},split={split},demos={demos}"), tasks, complete, demos
        )
    return path
