"""``dcvla data import-mcap`` (``export-mcap``, which also reads runs, is in framework.results.run_mcap)."""

from __future__ import annotations

import argparse
from pathlib import Path

from framework.core.cli import SubParsers, add_command


def _cmd_import(args: argparse.Namespace) -> int:
    from framework.data.mcap_io.importer import import_mcap

    result = import_mcap(Path(args.source), Path(args.map), Path(args.out))
    print(f"wrote {result['root']}: {result['episodes']} episode(s), {result['frames']} frames")
    return 0


def add_import_mcap_command(parent: SubParsers) -> None:
    """``dcvla data import-mcap SOURCE --map MAP --out DIR``."""
    p = add_command(
        parent, "import-mcap", help="MCAP robot recordings / human demo videos -> a LeRobot v3.0 dataset"
    )
    p.add_argument(
        "source", help="an .mcap file (one episode) or a directory of them (one episode each, sorted)"
    )
    p.add_argument("--map", required=True, help="map file (YAML): topics -> features; see docs/real_robot.md")
    p.add_argument("--out", required=True, help="new dataset directory")
    p.set_defaults(func=_cmd_import)
