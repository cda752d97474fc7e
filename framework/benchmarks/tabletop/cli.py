"""The tabletop benchmark's command: ``dcvla data generate tabletop``."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from framework.core.cli import SubParsers, add_command, add_group


def _cmd_generate(args: argparse.Namespace) -> int:
    from framework.benchmarks.tabletop.generate import GenerationConfig, generate
    from framework.benchmarks.tabletop.splits import generation_tasks

    tasks = generation_tasks(args.split, args.tasks)
    config = GenerationConfig(
        tasks=tasks,
        split=args.split,
        episodes=args.episodes,
        eval_seeds=args.eval_seeds,
        image_size=args.image_size,
        seed=args.seed,
        max_attempts=args.max_attempts,
        vcodec=args.vcodec,
        privileged_state=args.privileged_state,
    )
    manifest = generate(config, args.out, workers=args.workers, progress=not args.no_progress)
    print_manifest(manifest, args.out)
    return 0


def print_manifest(manifest: dict[str, Any], out: str) -> None:
    """The datasets written and the experts' success rates per task and embodiment."""
    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 160)
    table = Table(
        "task",
        "Panda expert",
        "demonstrator",
        "demo expert",
        "retried seeds",
        title="scripted experts (successes / trials)",
    )
    for task, counts in manifest["experts"].items():
        cells = []
        for robot in ("panda", "demo"):
            c = counts.get(robot, {"trials": 0, "successes": 0})
            rate = f" ({100 * c['successes'] / c['trials']:.0f} %)" if c["trials"] else ""
            cells.append(f"{c['successes']}/{c['trials']}{rate}")
        table.add_row(task, cells[0], counts["demonstrator"], cells[1], str(counts.get("retries", "")))
    console.print(table)
    for key, path in manifest["datasets"].items():
        count = manifest["episodes"].get(path)
        suffix = f" ({count} episodes)" if count is not None else f" ({manifest['eval_seeds']} seeds)"
        console.print(f"  {key:18s} {out}/{path}{suffix}")
    throughput = manifest["throughput"]
    if throughput["slots_made"]:
        console.print(
            f"  made {throughput['slots_made']} slot(s) in {throughput['seconds']} s with "
            f"{throughput['workers']} worker(s): {throughput['slots_per_minute']} per minute"
        )
    if manifest["failed_slots"]:
        console.print(
            f"  [yellow]given up (no seed both experts solved): {', '.join(manifest['failed_slots'])}"
        )


def add_generate_command(parent: SubParsers) -> None:
    """``dcvla data generate tabletop ...``."""
    generate = add_group(
        parent,
        "generate",
        help="generate a simulated benchmark's datasets",
        dest="benchmark",
        metavar="BENCHMARK",
    )
    p = add_command(
        generate, "tabletop", help="Panda training set, paired GR1 demos, evaluation seeds with their demos"
    )
    p.add_argument("--tasks", nargs="+", help="task names (default: all; see: dcvla benchmark info tabletop)")
    p.add_argument(
        "--split",
        help="training episodes for this split's seen tasks; evaluation seeds for its unseen tasks and "
        "held-out seeds for its seen ones "
        "(real_world, category_balanced, precision_sensitive; default: both for every task)",
    )
    p.add_argument("--episodes", type=int, default=10, help="Panda training episodes per task")
    p.add_argument("--eval-seeds", type=int, default=5, help="evaluation seeds per task")
    p.add_argument("--workers", type=int, default=1, help="parallel processes (2 give about 1.5x one)")
    p.add_argument("--image-size", type=int, default=128, help="square camera images, pixels")
    p.add_argument("--seed", type=int, default=0, help="generation seed (same seed, same datasets)")
    p.add_argument("--max-attempts", type=int, default=8, help="candidate seeds per episode before giving up")
    p.add_argument("--vcodec", choices=["libsvtav1", "h264"], default="libsvtav1", help="video codec")
    p.add_argument(
        "--privileged-state",
        action="store_true",
        help="debugging switch: the robot state also holds every object's position and joint positions",
    )
    p.add_argument("--out", required=True, help="output directory (a killed run resumes here)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_generate)
