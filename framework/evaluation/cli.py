"""``dcvla eval RUN_DIR``: the command line of :func:`framework.evaluation.evaluator.evaluate`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from framework.core.cli import SubParsers, add_command


def _cmd_eval(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from framework.config.schema import EvalConfig
    from framework.core.errors import InvalidInputError
    from framework.evaluation.evaluator import evaluate

    flags = {
        "episodes": args.episodes,
        "tasks": args.tasks,
        "split": args.split,
        "workers": args.workers,
        "videos_per_task": args.videos,
        "demos": args.demos,
        "max_steps": args.max_steps,
        "executed_steps": args.executed_steps,
    }
    try:
        overrides = EvalConfig(**{k: v for k, v in flags.items() if v is not None})
    except ValidationError as exc:
        option = {"videos_per_task": "videos"}
        problems = "; ".join(
            f"--{option.get(str(e['loc'][0]), str(e['loc'][0])).replace('_', '-')}: {e['msg']} "
            f"(got {e['input']!r})"
            for e in exc.errors()
        )
        raise InvalidInputError(f"dcvla eval: {problems}") from exc
    summary = evaluate(
        args.run_dir,
        overrides,
        progress=not args.no_progress,
        overwrite=args.overwrite,
        checkpoint=args.checkpoint,
        swapped_demos=args.swapped_demos,
    )
    from framework.evaluation.records import eval_dir_of

    print_summary(summary, eval_dir_of(Path(args.run_dir), args.checkpoint, args.swapped_demos))
    return 0


def print_summary(summary: dict[str, Any], eval_dir: Path) -> None:
    """The per-task table (episodes, success rate, failures) and where the files are."""
    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 160)
    title = f"{summary['run_dir']} (step {summary['checkpoint_step']}, {summary['demos']} demos)"
    from framework.evaluation.stats import wilson_interval

    def rate(k: int, n: int) -> str:
        if not n:
            return "-"
        low, high = wilson_interval(k, n)
        return f"{100 * k / n:.1f} % [{100 * low:.0f}, {100 * high:.0f}]"

    table = Table("task", "split", "n", "success rate [95% CI]", "failures", title=title)
    for task, entry in summary["tasks"].items():
        failures = ", ".join(f"{k} {v}" for k, v in sorted(entry["failures"].items()))
        table.add_row(
            task,
            entry.get("split", "unseen"),
            str(entry["episodes"]),
            rate(entry["successes"], entry["episodes"]),
            failures,
        )
    for split, pooled in summary.get("splits", {}).items():
        table.add_row(
            f"{split} tasks",
            split,
            str(pooled["episodes"]),
            rate(pooled["successes"], pooled["episodes"]),
            "",
            style="bold",
        )
    n, k = summary["episodes"], summary["successes"]
    table.add_row("all", "", str(n), rate(k, n), "", style="bold")
    console.print(table)
    if not summary["complete"]:
        console.print("[yellow]incomplete: rerun the same command to finish the remaining episodes")
    console.print(f"  records:  {eval_dir / 'episodes.jsonl'}\n  summary:  {eval_dir / 'summary.json'}")
    if (eval_dir / "videos").is_dir():
        console.print(f"  videos:   {eval_dir / 'videos'}")


def add_eval_command(parent: SubParsers) -> None:
    """``dcvla eval RUN_DIR ...``."""
    summary = "roll a trained run out on its benchmark's evaluation seeds (resumes a killed evaluation)"
    p = add_command(
        parent,
        "eval",
        help=summary,
        description=f"{summary}. Settings default to the run's eval: block; the options below override it.",
    )
    p.add_argument("run_dir", help="run directory of dcvla train (config.yaml, checkpoints)")
    p.add_argument("--episodes", type=int, help="the first N evaluation seeds per task (default: all)")
    p.add_argument(
        "--split",
        choices=["seen", "unseen", "all"],
        help="seen: held-out seeds of the training tasks; unseen: tasks never trained on (default: the run's "
        "eval.split, all)",
    )
    p.add_argument("--tasks", nargs="+", help="evaluation tasks (default: every task with evaluation seeds)")
    p.add_argument("--workers", type=int, help="environment processes (1: in this process)")
    p.add_argument("--videos", type=int, help="rollout videos of each task's first N episodes")
    p.add_argument(
        "--demos", choices=["cross", "same"], help="conditioning demos (default: the training kind)"
    )
    p.add_argument("--max-steps", type=int, help="step limit of every episode (default: each task's)")
    p.add_argument("--executed-steps", type=int, help="actions executed per chunk before re-planning (<= H)")
    p.add_argument(
        "--checkpoint",
        type=int,
        metavar="STEP",
        help="evaluate this step's checkpoint into RUN_DIR/eval_checkpoints/step_XXXXXXXX (default: the "
        "latest, into RUN_DIR/eval)",
    )
    p.add_argument(
        "--swapped-demos",
        action="store_true",
        help="condition every episode on another episode's demo (the same instruction's other task, else "
        "the same task's other seed) into RUN_DIR/eval_swapped_demos (dcvla analyze demo-use compares)",
    )
    p.add_argument("--overwrite", action="store_true", help="discard an evaluation with other settings")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_eval)
