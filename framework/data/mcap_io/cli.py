"""``dcvla data import-mcap`` and ``dcvla data export-mcap``."""

from __future__ import annotations

import argparse
from pathlib import Path


def _cmd_import(args: argparse.Namespace) -> int:
    from framework.data.mcap_io.importer import import_mcap

    result = import_mcap(Path(args.source), Path(args.map), Path(args.out))
    print(f"wrote {result['root']}: {result['episodes']} episode(s), {result['frames']} frames")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from framework.data.mcap_io.exporter import export_mcap

    result = export_mcap(
        Path(args.source), Path(args.out), args.episode, device=args.device, trace_every=args.trace_every
    )
    total = sum(result["messages"].values())
    traces = " with predicted traces" if result["predicted_traces"] else ""
    print(f"wrote {result['out']}: {total} messages on {len(result['messages'])} topics{traces}")
    return 0


def add_mcap_commands(data: argparse._SubParsersAction) -> None:
    """Register ``import-mcap`` and ``export-mcap`` under ``dcvla data``."""
    p = data.add_parser(
        "import-mcap", help="MCAP robot recordings / human demo videos -> a LeRobot v3.0 dataset"
    )
    p.add_argument(
        "source", help="an .mcap file (one episode) or a directory of them (one episode each, sorted)"
    )
    p.add_argument("--map", required=True, help="map file (YAML): topics -> features; see docs/real_robot.md")
    p.add_argument("--out", required=True, help="new dataset directory")
    p.set_defaults(func=_cmd_import)
    p = data.add_parser(
        "export-mcap",
        help="one episode of a dataset or a run (with predicted traces) -> an MCAP file for Foxglove",
    )
    p.add_argument("source", help="a run directory (config.yaml) or a LeRobot v3.0 dataset")
    p.add_argument("--out", required=True, help="the .mcap file to write")
    p.add_argument("--episode", type=int, default=0, help="episode index (default 0)")
    p.add_argument("--device", default="cpu", help="where a run's policy predicts traces (default cpu)")
    p.add_argument("--trace-every", type=int, default=1, help="predict traces every N frames (default 1)")
    p.set_defaults(func=_cmd_export)
