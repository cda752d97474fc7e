"""``dcvla benchmark experts tabletop``: each task x embodiment scripted expert over many seeds, no cameras.

The generator keeps only episodes both experts solve and retries another seed otherwise, so a weak expert
costs generation time and biases the layouts it keeps; this table says how often each one succeeds. With
``perturb`` every episode's initial positions get a uniform perturbation of that size (~1e-6: what another
CPU's floating point does to a contact-rich rollout, ``TabletopEnv.perturb_positions``), so that one machine
shows the spread a seed has across machines.
"""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from framework.benchmarks.tabletop.tasks import TASKS

TARGET_RATE = 0.95  # the success rate every expert should reach (issue 31)


def demonstrator(task: str) -> str:
    """The cross-embodiment demonstrator of ``task`` (the GR1, or the task's substitute arm)."""
    return (TASKS[task].demo_robot or "gr1").lower()


def measure_cell(task: str, robot: str, seeds: Sequence[int], perturb: float = 0.0) -> dict[str, Any]:
    """One task x robot cell: the expert's episodes from ``seeds`` (no cameras).

    Returns:
        ``{"task", "robot", "trials", "successes", "rate", "failed_seeds", "mean_steps"}`` (``mean_steps``
        over the successful episodes, None without any).
    """
    from framework.benchmarks.tabletop.env import TabletopEnv
    from framework.benchmarks.tabletop.experts import run_expert

    env = TabletopEnv(task, robot=robot, cameras=())
    try:
        runs = [(seed, run_expert(env, seed, perturb=perturb)) for seed in seeds]
    finally:
        env.close()
    wins = [r["steps"] for _, r in runs if r["success"]]
    return {
        "task": task,
        "robot": robot,
        "trials": len(runs),
        "successes": len(wins),
        "rate": len(wins) / len(runs) if runs else 0.0,
        "failed_seeds": [seed for seed, r in runs if not r["success"]],
        "mean_steps": sum(wins) / len(wins) if wins else None,
    }


def _cell(args: tuple[str, str, list[int], float]) -> dict[str, Any]:
    return measure_cell(*args)


def expert_table(
    tasks: Sequence[str] | None = None,
    seeds: int = 20,
    first_seed: int = 0,
    perturb: float = 0.0,
    workers: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """Measure the Panda expert and the demonstrator of every task over ``seeds`` seeds.

    Args:
        tasks: Task names (None: every task).
        seeds: Seeds per cell, ``first_seed .. first_seed + seeds - 1``.
        first_seed: The first seed.
        perturb: Initial-state perturbation scale (0: none).
        workers: Parallel processes (cells are the unit of work).
        progress: Show a progress bar.

    Returns:
        ``{"settings": {...}, "target_rate", "cells": [measure_cell(...), ...], "below_target": [names]}``.
    """
    from tqdm import tqdm

    names = list(tasks or TASKS)
    unknown = [t for t in names if t not in TASKS]
    if unknown:
        raise KeyError(f"unknown tabletop tasks {unknown}; known: {', '.join(TASKS)}")
    if seeds < 1:
        raise ValueError(f"--seeds: must be >= 1, got {seeds}")
    seed_list = list(range(first_seed, first_seed + seeds))
    jobs = [(t, r, seed_list, perturb) for t in names for r in ("panda", demonstrator(t))]
    bar = tqdm(total=len(jobs), desc="expert cells", unit="cell", disable=not progress, file=sys.stderr)
    cells: list[dict[str, Any]] = []
    if workers <= 1:
        for job in jobs:
            cells.append(_cell(job))
            bar.update()
    else:
        context = multiprocessing.get_context("spawn")  # MuJoCo's GL state does not survive a fork
        with ProcessPoolExecutor(workers, mp_context=context) as pool:
            for cell in pool.map(_cell, jobs):
                cells.append(cell)
                bar.update()
    bar.close()
    below = [f"{c['task']}/{c['robot']}" for c in cells if c["rate"] < TARGET_RATE]
    return {
        "settings": {"seeds": seeds, "first_seed": first_seed, "perturb": perturb, "tasks": names},
        "target_rate": TARGET_RATE,
        "cells": cells,
        "below_target": below,
    }


def print_expert_table(table: dict[str, Any]) -> None:
    """The table for people: one row per task, Panda and demonstrator side by side, cells below target red."""
    from rich.console import Console
    from rich.table import Table

    s = table["settings"]
    title = (
        f"scripted experts, seeds {s['first_seed']}..{s['first_seed'] + s['seeds'] - 1}"
        + (f", initial state perturbed by {s['perturb']:g}" if s["perturb"] else "")
        + " (successes / trials, mean steps of the successes)"
    )
    out = Table("task", "Panda", "demonstrator", "demonstrator expert", title=title)
    by_task: dict[str, dict[str, dict[str, Any]]] = {}
    for cell in table["cells"]:
        by_task.setdefault(cell["task"], {})[cell["robot"]] = cell

    def fmt(cell: dict[str, Any]) -> str:
        steps = f", {cell['mean_steps']:.0f} steps" if cell["mean_steps"] is not None else ""
        text = f"{cell['successes']}/{cell['trials']} ({100 * cell['rate']:.0f} %{steps})"
        return f"[red]{text}[/red]" if cell["rate"] < table["target_rate"] else text

    for task, cells in by_task.items():
        demo = demonstrator(task)
        out.add_row(task, fmt(cells["panda"]), demo, fmt(cells[demo]))
    console = Console(width=None if sys.stdout.isatty() else 140)
    console.print(out)
    if table["below_target"]:
        console.print(
            f"below {100 * table['target_rate']:.0f} %: {', '.join(table['below_target'])} "
            "(their failed seeds: --json)"
        )
    else:
        console.print(f"every expert at or above {100 * table['target_rate']:.0f} %")
