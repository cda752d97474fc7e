"""``dcvla benchmark info tabletop``: the tasks, their instructions, categories and TIR, and the splits.

Reads the task registry and the committed TIR metadata only: no simulator is started.
"""

from __future__ import annotations

import sys
from typing import Any

from framework.benchmarks.tabletop.splits import SPLITS
from framework.benchmarks.tabletop.tasks import FAMILIES, TASKS
from framework.benchmarks.tabletop.tir import TIR_CAMERA, TIR_FILE, load_tir


def benchmark_info() -> dict[str, Any]:
    """The benchmark's metadata.

    Returns:
        ``{"tasks": [{"name", "instruction", "category", "demo_camera", "demo_robot", "max_steps", "tir",
        "family", "splits": {split: "seen" | "unseen" | None}}], "splits": {name: {"description", "seen",
        "unseen"}}, "families": {name: {"tasks", "instruction", "chance"}}, "tir": {"camera", "file"}}``;
        ``chance`` is the most a policy that ignores its demo can succeed on, as a share of its success on
        the family's targets (one target of ``len(tasks)``).
    """
    tir = load_tir() if TIR_FILE.is_file() else {}
    tasks = []
    for name, spec in TASKS.items():
        membership: dict[str, str | None] = {}
        for split in SPLITS.values():
            membership[split.name] = (
                "unseen" if name in split.unseen else "seen" if name in split.seen else None
            )
        tasks.append(
            {
                "name": name,
                "instruction": spec.instruction,
                "category": spec.category,
                "demo_camera": spec.demo_camera,
                "demo_robot": (spec.demo_robot or "gr1").lower(),
                "max_steps": spec.max_steps,
                "tir": tir.get(name),
                "family": spec.family,
                "splits": membership,
            }
        )
    splits = {
        s.name: {"description": s.description, "seen": list(s.seen), "unseen": list(s.unseen)}
        for s in SPLITS.values()
    }
    families = {
        name: {
            "tasks": list(members),
            "instruction": TASKS[members[0]].instruction,
            "chance": 1 / len(members),
        }
        for name, members in FAMILIES.items()
    }
    return {
        "tasks": tasks,
        "splits": splits,
        "families": families,
        "tir": {"camera": TIR_CAMERA, "file": str(TIR_FILE)},
    }


def print_benchmark_info(info: dict[str, Any]) -> None:
    """A rich table of the tasks and one line per split."""
    from rich.console import Console
    from rich.table import Table

    split_names = list(info["splits"])
    table = Table("task", "instruction", "category", "demo cam", "TIR %", *split_names, title="tabletop")
    for task in info["tasks"]:
        tir = "-" if task["tir"] is None else f"{100 * task['tir']:.2f}"
        cells = [task["splits"][s] or "" for s in split_names]
        table.add_row(task["name"], task["instruction"], task["category"], task["demo_camera"], tir, *cells)
    console = Console(width=None if sys.stdout.isatty() else 160)
    console.print(table)
    for name, split in info["splits"].items():
        unseen = ", ".join(split["unseen"]) or "none (held-out seeds of the seen tasks)"
        console.print(f"[bold]{name}[/bold]: {split['description']}; unseen: {unseen}")
    for name, family in info["families"].items():
        tasks, instruction = ", ".join(family["tasks"]), family["instruction"]
        console.print(
            f"[bold]{name}[/bold] (demo-needed): {tasks} under {instruction!r}; a policy ignoring its "
            f"demo: at most {family['chance']:.0%} of its success on the targets"
        )
    console.print(f"TIR: share of the '{info['tir']['camera']}' view covered by the target region at reset")
