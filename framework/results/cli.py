"""The results commands: ``dcvla table`` and ``dcvla analyze tir`` (registered by ``framework.cli``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from framework.results import FORMATS


def benchmark_tir() -> dict[str, float] | None:
    """``{task: TIR percent}`` of the tabletop benchmark's metadata (None when it cannot be read)."""
    from framework.benchmarks.tabletop.tir import load_tir

    try:
        return {task: 100 * value for task, value in load_tir().items()}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _cmd_table(args: argparse.Namespace) -> int:
    from framework.atomic import atomic_write_text
    from framework.results.collect import collect_results
    from framework.results.plots import write_plots
    from framework.results.render import render_table, table_notes
    from framework.results.tables import build_table

    results = collect_results(args.path)
    tir = benchmark_tir()
    table = build_table(results, tir)
    text = render_table(table, args.format)
    notes = table_notes(table)[1:] if args.format == "csv" else []  # csv has no room for them
    if args.out:
        out = Path(args.out)
        atomic_write_text(out, text)
        report, directory, stem = sys.stdout, out.parent, out.stem
        print(f"wrote {out}", file=report)
    else:
        sys.stdout.write(text)
        report, directory, stem = sys.stderr, results.root, "table"
    for note in notes:
        print(note, file=report)
    plots = [] if args.no_plots else write_plots(table, tir, directory, stem)
    for path in plots:
        print(f"plot: {path}", file=report)
    return 0


def _cmd_analyze_tir(args: argparse.Namespace) -> int:
    from framework.results.tir_analysis import (
        correlations_json,
        format_correlations,
        read_results_csv,
        tir_correlations,
    )

    results = read_results_csv(args.csv)
    correlations = tir_correlations(results, args.method)
    if args.json:
        print(json.dumps(correlations_json(correlations), indent=2))
    else:
        sys.stdout.write(format_correlations(results, args.method, correlations))
    return 0


def add_table_command(sub: Any) -> None:
    """``dcvla table FILE_OR_RUNS_DIR [--format md|latex|csv] [--out PATH] [--no-plots]``."""
    p = sub.add_parser(
        "table", help="tabulate evaluated runs as the experiment's table: block says (the paper's Tables 1-3)"
    )
    p.add_argument(
        "path",
        metavar="FILE_OR_RUNS_DIR",
        help="experiment file (its grid's run directories) or a folder of run directories (searched below)",
    )
    p.add_argument("--format", choices=FORMATS, default="md", help="output format (default: md)")
    p.add_argument(
        "--out", help="write the table to this file (atomically); plots go next to it as <stem>_*.png"
    )
    p.add_argument("--no-plots", action="store_true", help="write no plots")
    p.set_defaults(func=_cmd_table)


def add_analyze_command(sub: Any) -> None:
    """``dcvla analyze tir RESULTS.csv --method NAME [--json]``."""
    analyze = sub.add_parser("analyze", help="analyses of results tables").add_subparsers(
        dest="analysis", required=True, metavar="ANALYSIS"
    )
    p = analyze.add_parser(
        "tir", help="Spearman's rho of TIR and a method's per-task gain over the others (paper §4.3)"
    )
    p.add_argument(
        "csv",
        metavar="RESULTS.csv",
        help="columns task,method,success_rate,tir (percent; dcvla table --format csv)",
    )
    p.add_argument("--method", required=True, help="the method whose per-task gains are tested")
    p.add_argument(
        "--json", action="store_true", help='print {"<method>": {"rho": R, "p": P}, ..., "strongest": ...}'
    )
    p.set_defaults(func=_cmd_analyze_tir)
