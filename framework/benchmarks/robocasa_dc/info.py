"""``dcvla benchmark info robocasa_dc``: tasks, categories, horizons, TIR and splits (no simulator)."""

from __future__ import annotations

import sys
from typing import Any

from framework.benchmarks.robocasa_dc.splits import EVAL_SEEDS, SPLITS
from framework.benchmarks.robocasa_dc.tasks import INSTRUCTION_SOURCE, TASKS, TRAINING_INSTRUCTION_KEY


def benchmark_info() -> dict[str, Any]:
    """The benchmark's metadata.

    Returns:
        ``{"tasks": [{"name", "category", "horizon", "tir", "splits": {split: "seen" | "unseen"}}],
        "splits": {name: {"description", "seen", "unseen"}}, "eval_seeds", "instructions"}``.
    """
    tasks = [
        {
            "name": t.name,
            "category": t.category,
            "horizon": t.horizon,
            "tir": t.tir / 100,  # a fraction, as the tabletop benchmark reports it
            "splits": {s.name: "unseen" if t.name in s.unseen else "seen" for s in SPLITS.values()},
        }
        for t in TASKS.values()
    ]
    splits = {
        s.name: {"description": s.description, "seen": list(s.seen), "unseen": list(s.unseen)}
        for s in SPLITS.values()
    }
    return {
        "tasks": tasks,
        "splits": splits,
        "eval_seeds": list(EVAL_SEEDS),
        "instructions": {"evaluation": INSTRUCTION_SOURCE, "training": TRAINING_INSTRUCTION_KEY},
    }


def print_benchmark_info(info: dict[str, Any]) -> None:
    """A rich table of the tasks and one line per split."""
    from rich.console import Console
    from rich.table import Table

    names = list(info["splits"])
    table = Table("task", "category", "horizon", "TIR %", *names, title="robocasa_dc (RoboCasa v0.2)")
    for task in info["tasks"]:
        table.add_row(
            task["name"],
            task["category"],
            str(task["horizon"]),
            f"{100 * task['tir']:.3f}",
            *[task["splits"][s] for s in names],
        )
    console = Console(width=None if sys.stdout.isatty() else 160)
    console.print(table)
    for name, split in info["splits"].items():
        console.print(f"  {name}: unseen {', '.join(split['unseen']) or '(none)'} - {split['description']}")
    seeds = info["eval_seeds"]
    console.print(f"  evaluation seeds per task: {len(seeds)} ({seeds[0]}..{seeds[-1]})")
    console.print(f"  instructions: {info['instructions']}")
