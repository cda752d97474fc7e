"""The ``dcvla`` command line: the command tree, built from each area's ``add_<name>_command`` functions.

Exit codes: 0 success, 2 invalid input (experiment file, dataset, argument), 1 any other failure,
128 + signal number when training was interrupted by SIGTERM/SIGINT (after writing a checkpoint) or an
evaluation by SIGTERM (after recording its finished episodes).
"""

from __future__ import annotations

import argparse
import logging
import shlex
import sys
from collections.abc import Sequence

from framework.core.cli import add_group
from framework.core.errors import DcvlaError, Interrupted

log = logging.getLogger("dcvla")

DESCRIPTION = (
    "Train, evaluate, serve and compare demo-conditioned vision-language-action policies "
    "(SeeTraceAct, Vid2Robot, UniSkill, ViVLA) on a GR00T N1.5-style backbone."
)
EPILOG = (
    "exit codes: 0 success, 2 invalid input (experiment file, dataset, argument), 1 any other failure, "
    "128 + the signal number when training was interrupted by SIGTERM/SIGINT (after writing a checkpoint) "
    "or an evaluation by SIGTERM (after recording its finished episodes)"
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``dcvla``.

    Each area's ``cli`` module adds its commands with one ``add_<name>_command(parent)`` per command
    (``framework.core.cli``); the ``data`` group, fed by several areas, is made here.
    """
    from framework.benchmarks.cli import add_benchmark_command
    from framework.benchmarks.tabletop.cli import add_generate_command
    from framework.config.cli import add_methods_command, add_validate_command
    from framework.data.cli import (
        add_add_traces_command,
        add_info_command,
        add_merge_command,
        add_synth_command,
    )
    from framework.data.mcap_io.cli import add_import_mcap_command
    from framework.evaluation.cli import add_eval_command
    from framework.perf.cli import add_bench_command
    from framework.results.cli import add_analyze_command, add_table_command
    from framework.results.run_mcap import add_export_mcap_command
    from framework.runs.cli import add_run_command
    from framework.serving.cli import add_serve_command
    from framework.training.cli import add_pretrain_command, add_train_command

    parser = argparse.ArgumentParser(prog="dcvla", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    top = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (add_methods_command, add_validate_command, add_train_command):
        add(top)
    data = add_group(top, "data", help="dataset tools", dest="data_command")
    for add in (
        add_info_command,
        add_add_traces_command,
        add_merge_command,
        add_synth_command,
        add_import_mcap_command,
        add_export_mcap_command,
        add_generate_command,
    ):
        add(data)
    for add in (
        add_benchmark_command,
        add_eval_command,
        add_run_command,
        add_table_command,
        add_analyze_command,
        add_serve_command,
        add_bench_command,
        add_pretrain_command,
    ):
        add(top)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``dcvla``; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format="[dcvla] %(message)s")
    try:
        return args.func(args)
    except Interrupted as exc:  # training (with --resume) or evaluation (as it was) resumes
        flag = [exc.resume_flag] if exc.resume_flag and exc.resume_flag not in argv else []
        print(f"{exc}\n  resume with: {shlex.join(['dcvla', *argv, *flag])}", file=sys.stderr)
        return exc.exit_code
    except DcvlaError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
