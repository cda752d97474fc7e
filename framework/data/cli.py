"""``dcvla data info | add-traces | merge | synth``: the dataset tools of the data layer."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from framework.core.cli import SubParsers, add_command
from framework.core.errors import InvalidInputError


def _cmd_data_info(args: argparse.Namespace) -> int:
    from framework.data.info import collection_summary

    print(json.dumps(collection_summary(Path(args.path)), indent=2))
    return 0


def _cmd_data_add_traces(args: argparse.Namespace) -> int:
    from framework.data.add_traces import add_traces

    calibration = Path(args.cameras) if args.cameras else None
    preset = "robocasa" if args.robocasa else None
    added = add_traces(
        Path(args.dataset), calibration, overwrite=args.overwrite, preset=preset, eef_key=args.eef_key
    )
    print(f"added {len(added)} column(s) to {args.dataset}: {', '.join(added)}")
    return 0


def _cmd_data_merge(args: argparse.Namespace) -> int:
    from framework.data.merge import merge_datasets

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    result = merge_datasets(
        args.sources, args.out, args.episodes_per_source, args.vcodec, args.pair_with, log=log
    )
    pairs = f", {result['pairs']} pair(s)" if result["pairs"] is not None else ""
    print(
        f"wrote {result['out']}: {result['episodes']} episode(s), {result['frames']} frame(s), "
        f"{result['tasks']} task(s){pairs}"
    )
    return 0


def _cmd_data_synth(args: argparse.Namespace) -> int:
    from framework.core.overrides import apply_overrides
    from framework.data.synthetic import write_synthetic_dataset
    from framework.data.synthetic.config import SyntheticDataConfig

    raw = apply_overrides({}, args.set, source="--set")
    try:
        config = SyntheticDataConfig.model_validate(raw)
    except Exception as exc:  # pydantic.ValidationError
        raise InvalidInputError(f"--set: invalid synthetic dataset options: {exc}") from exc
    out = Path(args.out)
    if out.exists():
        raise InvalidInputError(f"{out}: already exists; choose a new directory")
    demo = Path(args.demo_out) if args.demo_out else None
    write_synthetic_dataset(out, config, demo_root=demo)
    print(f"wrote {out}" + (f" and paired demos {demo}" if demo else ""))
    return 0


def add_info_command(parent: SubParsers) -> None:
    """``dcvla data info PATH``."""
    p = add_command(
        parent,
        "info",
        help="check a LeRobot v3.0 or GR00T v2 dataset's files and print a JSON summary (or of each one "
        "under a directory)",
    )
    p.add_argument("path", help="dataset root (holds meta/info.json) or a directory of datasets")
    p.set_defaults(func=_cmd_data_info)


def add_add_traces_command(parent: SubParsers) -> None:
    """``dcvla data add-traces DATASET``."""
    p = add_command(
        parent,
        "add-traces",
        help="project end-effector positions into each static camera (trace label columns)",
    )
    p.add_argument("dataset", help="LeRobot v3.0 dataset root with observation.eef_pos")
    p.add_argument("--cameras", help="calibration YAML/JSON (default: the dataset's meta/cameras.json)")
    p.add_argument(
        "--robocasa",
        action="store_true",
        help="GR00T RoboCasa data (merged to v3.0): RoboCasa's base-mounted left/right views and "
        "state.end_effector_position_relative, no calibration file",
    )
    p.add_argument("--eef-key", help="end-effector position feature (default: observation.eef_pos)")
    p.add_argument("--overwrite", action="store_true", help="recompute existing trace columns")
    p.set_defaults(func=_cmd_data_add_traces)


def add_merge_command(parent: SubParsers) -> None:
    """``dcvla data merge SRC ... --out DIR``."""
    p = add_command(parent, "merge", help="merge datasets (v3.0 or GR00T v2) into one LeRobot v3.0 dataset")
    p.add_argument("sources", nargs="+", metavar="SRC", help="source dataset roots, merged in this order")
    p.add_argument("--out", required=True, help="new dataset directory")
    p.add_argument("--episodes-per-source", type=int, help="only the first N episodes of each source")
    p.add_argument("--vcodec", choices=["libsvtav1", "h264"], default="libsvtav1", help="video codec")
    p.add_argument("--pair-with", help="merged robot dataset the demo sources pair with (meta/pairing.json)")
    p.set_defaults(func=_cmd_data_merge)


def add_synth_command(parent: SubParsers) -> None:
    """``dcvla data synth OUT``."""
    p = add_command(
        parent, "synth", help="write the procedural synthetic tabletop dataset (and paired demos)"
    )
    p.add_argument("out", help="new dataset directory")
    p.add_argument("--demo-out", help="also write a paired cross-embodiment demo dataset here")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="e.g. num_tasks=2")
    p.set_defaults(func=_cmd_data_synth)
