"""``dcvla benchmark info NAME``: any registered benchmark's tasks, splits and metadata (no simulator)."""

from __future__ import annotations

import argparse
import json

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


def add_benchmark_command(parent: SubParsers) -> None:
    """``dcvla benchmark info NAME`` (NAME: a registered benchmark)."""
    bench = add_group(parent, "benchmark", help="registered benchmarks", dest="benchmark_command")
    p = add_command(bench, "info", help="tasks, instructions, categories, TIR and splits of a benchmark")
    p.add_argument("benchmark", choices=BENCHMARKS.names(), help="registered benchmark name")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_cmd_info)
