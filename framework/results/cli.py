"""The results commands: ``dcvla table`` and ``dcvla analyze tir | learning | demo-use | demo-features``.

See docs/results.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from framework.core.cli import SubParsers, add_command, add_group
from framework.results import FORMATS


def benchmark_tir() -> dict[str, float] | None:
    """``{task: TIR percent}`` of the tabletop benchmark's metadata (None when it cannot be read)."""
    from framework.benchmarks.tabletop.tir import load_tir

    try:
        return {task: 100 * value for task, value in load_tir().items()}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def write_table(
    path: str | Path, fmt: str = "md", out: Path | None = None, plots: bool = True
) -> tuple[str, list[str]]:
    """Tabulate an experiment file's runs (or a folder of runs), as ``dcvla table`` does.

    Args:
        path: Experiment file or folder of run directories.
        fmt: ``md``, ``latex`` or ``csv``.
        out: File to write the table to (atomically; plots go next to it as ``<stem>_*.png``); None: the
            table is only returned, plots go to the runs' folder as ``table_*.png``.
        plots: Write the plots.

    Returns:
        The table text, and the messages (notes, files written).
    """
    from framework.core.atomic import atomic_write_text
    from framework.results.collect import collect_results
    from framework.results.plots import write_plots
    from framework.results.render import render_table, table_notes
    from framework.results.tables import build_table

    results = collect_results(path)
    tir = benchmark_tir()
    table = build_table(results, tir)
    text = render_table(table, fmt)
    notes = table_notes(table)[1:] if fmt == "csv" else []  # csv has no room for them
    lines = []
    if out is not None:
        atomic_write_text(out, text)
        directory, stem = out.parent, out.stem
        lines.append(f"wrote {out}")
    else:
        directory, stem = results.root, "table"
    lines += notes
    lines += [f"plot: {p}" for p in (write_plots(table, tir, directory, stem) if plots else [])]
    return text, lines


def _cmd_table(args: argparse.Namespace) -> int:
    text, messages = write_table(
        args.path, args.format, Path(args.out) if args.out else None, not args.no_plots
    )
    if not args.out:
        sys.stdout.write(text)
    for message in messages:
        print(message, file=sys.stdout if args.out else sys.stderr)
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


def _cmd_analyze_learning(args: argparse.Namespace) -> int:
    from framework.results.learning_curve import curve_points, format_points, plot_learning_curves

    points = curve_points([Path(p) for p in args.run_dirs])
    if args.json:
        print(json.dumps([p.to_json() for p in points], indent=2))
    else:
        print(format_points(points))
    if args.out:
        plotted = plot_learning_curves(points, Path(args.out))
        if plotted is not None and not args.json:
            print(f"plot: {plotted}")
    return 0


def _cmd_analyze_demo_use(args: argparse.Namespace) -> int:
    from framework.core.errors import InvalidInputError
    from framework.results.demo_use import demo_use, dumps, format_demo_use, plot_demo_use

    if args.episodes < 2:
        raise InvalidInputError(
            f"--episodes must be >= 2 (one episode's demo replaces another's), got {args.episodes}"
        )
    results = [demo_use(Path(p), args.episodes, args.device, args.seed) for p in args.run_dirs]
    sys.stdout.write(dumps(results) + "\n" if args.json else format_demo_use(results))
    if args.out:
        plotted = plot_demo_use(results, Path(args.out))
        if plotted is not None and not args.json:
            print(f"plot: {plotted}")
    return 0


def _cmd_analyze_demo_features(args: argparse.Namespace) -> int:
    from framework.results.demo_features import format_demo_features, probe_demo_features

    results = [probe_demo_features(Path(p), args.device) for p in args.run_dirs]
    if args.json:
        print(json.dumps([r.to_json() for r in results], indent=2))
    else:
        sys.stdout.write(format_demo_features(results))
    return 0


def add_table_command(parent: SubParsers) -> None:
    """``dcvla table FILE_OR_RUNS_DIR [--format md|latex|csv] [--out PATH] [--no-plots]``."""
    p = add_command(
        parent,
        "table",
        help="tabulate evaluated runs as the experiment's table: block says (the paper's Tables 1-3)",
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


def add_analyze_command(parent: SubParsers) -> None:
    """``dcvla analyze tir RESULTS.csv --method NAME``; ``learning | demo-use | demo-features RUN_DIR``."""
    analyze = add_group(
        parent, "analyze", help="analyses of results tables", dest="analysis", metavar="ANALYSIS"
    )
    p = add_command(
        analyze, "tir", help="Spearman's rho of TIR and a method's per-task gain over the others (paper §4.3)"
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
    p = add_command(
        analyze,
        "learning",
        help="success vs training step of runs evaluated at several checkpoints (dcvla eval --checkpoint)",
    )
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run directories")
    p.add_argument("--out", help="write the plot here (PNG): one panel per split, one line per run")
    p.add_argument("--json", action="store_true", help="print the points as JSON (rates in percent)")
    p.set_defaults(func=_cmd_analyze_learning)
    p = add_command(
        analyze,
        "demo-use",
        help="how much a policy's actions change when its demo is swapped, against a new noise seed (~1: "
        "the demo is ignored)",
    )
    p.add_argument(
        "run_dirs", nargs="+", metavar="RUN_DIR", help="run directories (or checkpoint directories)"
    )
    p.add_argument("--episodes", type=int, default=16, help="held-out states probed, one per episode")
    p.add_argument("--device", default="cpu", help="where the policy runs")
    p.add_argument("--seed", type=int, default=0, help="seed of the probe frames and the demo swaps")
    p.add_argument("--json", action="store_true", help="print the results as JSON (one object per run)")
    p.add_argument(
        "--out",
        help="write the plot here (PNG): the ratios per run, and right vs swapped demos in closed loop",
    )
    p.set_defaults(func=_cmd_analyze_demo_use)
    p = add_command(
        analyze,
        "demo-features",
        help="a linear probe: do a run's demo features (frozen encoder, video tokens) tell a family's "
        "targets apart? (chance: 1 / targets)",
    )
    p.add_argument(
        "run_dirs", nargs="+", metavar="RUN_DIR", help="run directories (or checkpoint directories)"
    )
    p.add_argument("--device", default="cpu", help="where the encoder runs")
    p.add_argument("--json", action="store_true", help="print the results as JSON (one object per run)")
    p.set_defaults(func=_cmd_analyze_demo_features)
