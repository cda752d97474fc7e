"""``dcvla benchmark info NAME``: any registered benchmark's tasks, splits and metadata (no simulator)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from framework.core.atomic import atomic_write_text
from framework.core.cli import SubParsers, add_command, add_group
from framework.core.registry import BENCHMARKS


def _cmd_info(args: argparse.Namespace) -> int:
    benchmark = BENCHMARKS.get(args.benchmark).benchmark_class
    info = benchmark.info()
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        benchmark.print_info(info)
    return 0


def _cmd_experts(args: argparse.Namespace) -> int:
    benchmark = BENCHMARKS.get(args.benchmark).benchmark_class
    table = benchmark.expert_table(
        tasks=args.tasks,
        seeds=args.seeds,
        first_seed=args.first_seed,
        perturb=args.perturb,
        workers=args.workers,
        progress=not args.no_progress,
    )
    if args.out:
        atomic_write_text(Path(args.out), json.dumps(table, indent=2) + "\n")
    if args.json:
        print(json.dumps(table, indent=2))
    else:
        benchmark.print_expert_table(table)
    return 0


def add_benchmark_command(parent: SubParsers) -> None:
    """``dcvla benchmark info NAME`` and ``dcvla benchmark experts NAME`` (NAME: a registered benchmark)."""
    bench = add_group(parent, "benchmark", help="registered benchmarks", dest="benchmark_command")
    p = add_command(bench, "info", help="tasks, instructions, categories, TIR and splits of a benchmark")
    p.add_argument("benchmark", choices=BENCHMARKS.names(), help="registered benchmark name")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_cmd_info)
    p = add_command(bench, "experts", help="scripted experts' success per task and embodiment (no cameras)")
    p.add_argument("benchmark", choices=BENCHMARKS.names(), help="registered benchmark name")
    p.add_argument("--seeds", type=int, default=20, help="seeds per task and embodiment")
    p.add_argument("--first-seed", type=int, default=0, help="the first seed")
    p.add_argument(
        "--perturb",
        type=float,
        default=0.0,
        help="perturb every initial position by up to this much (1e-6: another CPU's rounding)",
    )
    p.add_argument("--tasks", nargs="+", help="task names (default: all)")
    p.add_argument("--workers", type=int, default=1, help="parallel processes")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--out", help="also write the table here (JSON)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_experts)
