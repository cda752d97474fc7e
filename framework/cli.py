"""The ``dcvla`` command line.

Exit codes: 0 success, 2 invalid input (experiment file, dataset, argument), 1 any other failure,
128 + signal number when training was interrupted by SIGTERM/SIGINT (after writing a checkpoint).
"""

from __future__ import annotations

import argparse
import logging
import shlex
import sys
from collections.abc import Sequence

from framework.core.errors import DcvlaError, TrainingInterrupted

log = logging.getLogger("dcvla")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``dcvla``: each package registers its own subcommands."""
    from framework.benchmarks.cli import add_benchmark_command
    from framework.benchmarks.tabletop.cli import add_generate_command
    from framework.config.cli import add_config_commands
    from framework.data.cli import add_data_commands
    from framework.data.mcap_io.cli import add_mcap_commands
    from framework.evaluation.cli import add_eval_command
    from framework.perf.cli import add_bench_command
    from framework.results.cli import add_analyze_command, add_table_command
    from framework.results.run_mcap import add_export_command
    from framework.runs.cli import add_run_command
    from framework.serving.cli import add_serve_command
    from framework.training.cli import add_pretrain_command, add_train_command

    parser = argparse.ArgumentParser(prog="dcvla", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_config_commands(sub)
    add_train_command(sub)
    data = sub.add_parser("data", help="dataset tools").add_subparsers(dest="data_command", required=True)
    add_data_commands(data)
    add_mcap_commands(data)
    add_export_command(data)
    add_generate_command(data)
    add_benchmark_command(sub)
    add_eval_command(sub)
    add_run_command(sub)
    add_table_command(sub)
    add_analyze_command(sub)
    add_serve_command(sub)
    add_bench_command(sub)
    add_pretrain_command(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``dcvla``; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format="[dcvla] %(message)s")
    try:
        return args.func(args)
    except TrainingInterrupted as exc:
        resume = shlex.join(["dcvla", *argv, *([] if "--resume" in argv else ["--resume"])])
        print(f"{exc}\n  resume with: {resume}", file=sys.stderr)
        return exc.exit_code
    except DcvlaError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
