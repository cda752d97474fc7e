"""``dcvla bench {train,infer,data,eval,serve,profile,peer,trees}`` (registered by ``framework.cli``)."""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path
from typing import Any

from framework.core.cli import SubParsers, add_command, add_group


def _work_dir(args: argparse.Namespace) -> tempfile.TemporaryDirectory | None:
    """A temporary work directory unless ``--work-dir`` keeps the datasets and caches between runs."""
    return None if args.work_dir else tempfile.TemporaryDirectory(prefix="dcvla_bench_")


def _run(args: argparse.Namespace, run: Any) -> dict[str, Any]:
    """Run ``run(work_dir)`` in ``--work-dir`` or a temporary directory removed afterwards."""
    tmp = _work_dir(args)
    try:
        work = Path(args.work_dir) if args.work_dir else Path(tmp.name)  # type: ignore[union-attr]
        payload = run(work)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return payload


def _sizes(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "methods": tuple(args.methods) if args.methods else None,
        "size": args.size,
        "batch_size": getattr(args, "batch_size", None),
        "warmup": args.warmup,
        "iters": args.iters,
        "device": args.device,
    }


def _train_config(args: argparse.Namespace) -> Any:
    from framework.perf.train import TrainBenchConfig

    return TrainBenchConfig.from_sizes(args.quick, **_sizes(args))


def _cmd_train(args: argparse.Namespace) -> int:
    from framework.perf.report import write_json
    from framework.perf.train import print_train, run_train_bench

    payload = _run(args, lambda work: run_train_bench(_train_config(args), work))
    print_train(payload)
    write_json(args.out, payload)
    return 0


def _cmd_infer(args: argparse.Namespace) -> int:
    from framework.perf.infer import InferBenchConfig, print_infer, run_infer_bench
    from framework.perf.report import write_json

    sizes = _sizes(args)
    sizes.pop("batch_size")
    cfg = InferBenchConfig.from_sizes(args.quick, **sizes)
    payload = _run(args, lambda work: run_infer_bench(cfg, work))
    print_infer(payload)
    write_json(args.out, payload)
    return 0


def _cmd_data(args: argparse.Namespace) -> int:
    from framework.perf.loader import print_data, run_data_bench
    from framework.perf.report import write_json

    payload = _run(args, lambda work: run_data_bench(_train_config(args), work, batches=args.batches))
    print_data(payload)
    write_json(args.out, payload)
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from framework.perf.evaluation import EvalBenchConfig, print_eval, run_eval_bench
    from framework.perf.report import write_json

    cfg = EvalBenchConfig.quick_config() if args.quick else EvalBenchConfig()
    overrides = {
        field: value
        for field, value in (
            ("size", args.size),
            ("eval_seeds", args.eval_seeds),
            ("rounds", args.rounds),
            ("max_steps", args.max_steps),
        )
        if value is not None
    }
    cfg = dataclasses.replace(cfg, **overrides)
    payload = _run(args, lambda work: run_eval_bench(cfg, work))
    print_eval(payload)
    write_json(args.out, payload)
    return 0


def _at_least(args: argparse.Namespace, **lows: int) -> None:
    """Raise InvalidInputError for a given option below its lowest value (``--iters 0``)."""
    from framework.core.errors import InvalidInputError

    for flag, low in lows.items():
        value = getattr(args, flag)
        if value is not None and value < low:
            raise InvalidInputError(f"--{flag} must be >= {low}, got {value}")


def _cmd_serve(args: argparse.Namespace) -> int:
    from framework.perf.report import write_json
    from framework.perf.serve import ServeBenchConfig, print_serve, run_serve_bench

    _at_least(args, clients=1, requests=1, warmup=0, iters=1)
    sizes = _sizes(args)
    sizes.pop("batch_size")
    sizes.update(clients=args.clients, requests=args.requests)
    cfg = ServeBenchConfig.from_sizes(args.quick, **sizes)
    payload = _run(args, lambda work: run_serve_bench(cfg, work))
    print_serve(payload)
    write_json(args.out, payload)
    return 0


def _cmd_profile(args: argparse.Namespace) -> int:
    from framework.perf.profile import ProfileConfig, print_profile, run_profile
    from framework.perf.report import write_json

    cfg = ProfileConfig(
        method=args.method,
        size=args.size,
        batch_size=args.batch_size,
        steps=args.steps,
        by_shape=args.by_shape,
        rows=args.rows,
        device=args.device,
        quick=args.quick,
    )
    payload = _run(args, lambda work: run_profile(cfg, work))
    print_profile(payload)
    write_json(args.out, payload)
    return 0


def _cmd_peer(args: argparse.Namespace) -> int:
    from framework.perf.peer import PeerBenchConfig, default_commands, print_peer, run_peer_bench
    from framework.perf.report import write_json

    cfg = PeerBenchConfig(
        sizes=tuple(args.sizes),
        rounds=args.rounds,
        iters=args.iters,
        warmup=args.warmup,
        batch_size=args.batch_size,
        views=args.views,
        threads=args.threads,
        precision=args.precision,
    )
    commands = default_commands(args.venv)  # fails first, with its message, where there is no venv
    payload = _run(args, lambda work: run_peer_bench(cfg, work, commands))
    print_peer(payload)
    write_json(args.out, payload)
    return 0


def _add_peer(bench: SubParsers) -> None:
    p = add_command(
        bench,
        "peer",
        help="dcvla's GR00T N1.5 beside lerobot 0.4.4's (parity venv), interleaved: train step, chunk",
    )
    p.add_argument(
        "--sizes",
        nargs="+",
        choices=["tiny", "small", "medium", "n1.5"],
        default=["small", "medium"],
        help="backbone presets, one after the other (default: small medium)",
    )
    p.add_argument("--rounds", type=int, default=3, help="timed rounds per size (default: 3)")
    p.add_argument("--iters", type=int, default=2, help="iterations per figure, side and round (default: 2)")
    p.add_argument("--warmup", type=int, default=1, help="untimed rounds per size (default: 1)")
    p.add_argument("--batch-size", type=int, default=4, help="samples per step and chunk (default: 4)")
    p.add_argument("--views", type=int, default=2, help="camera views per sample (default: 2)")
    p.add_argument("--threads", type=int, help="torch threads of both workers (default: this process's)")
    p.add_argument("--precision", choices=["fp32", "bf16"], default="fp32", help="bf16: CPU autocast")
    p.add_argument("--venv", help="the parity venv (default: $DCVLA_PARITY_VENV, else the setup script's)")
    p.add_argument("--work-dir", help="keep the workers' logs here (default: a temporary directory)")
    p.add_argument("--out", metavar="FILE.json", help="write the figures to this JSON file (atomically)")
    p.set_defaults(func=_cmd_peer)


def _cmd_trees(args: argparse.Namespace) -> int:
    from framework.perf.report import write_json
    from framework.perf.trees import bench_trees

    payload = bench_trees(
        args.base,
        args.workload,
        rounds=args.rounds,
        task=args.task,
        size=args.size,
        slots=args.slots,
        renders=args.renders,
        method=args.method,
        steps=args.steps,
    )
    rate = payload["units_per_minute"]
    print(
        f"{args.workload}: base {args.base} {rate['base']:.1f}/min, current tree {rate['current']:.1f}/min: "
        f"{payload['speedup']:.2f}x (median of {args.rounds} alternating rounds each)"
    )
    write_json(args.out, payload)
    return 0


def _add_trees(bench: SubParsers) -> None:
    p = add_command(
        bench, "trees", help="one workload in a base commit's tree and this one, alternating: ratio"
    )
    p.add_argument("--base", required=True, help="the commit to compare with (e.g. the one before a change)")
    p.add_argument(
        "--workload", choices=["generate", "render", "train"], default="generate", help="what to time"
    )
    p.add_argument("--rounds", type=int, default=3, help="runs per tree, alternating (default: 3)")
    p.add_argument("--task", default="which_push_block", help="tabletop task (default: which_push_block)")
    p.add_argument("--size", type=int, default=112, help="image size, px (default: 112)")
    p.add_argument("--slots", type=int, default=2, help="generate: training and evaluation slots each")
    p.add_argument("--renders", type=int, default=20, help="render: images per robot")
    p.add_argument("--method", default="no_demo", help="train: a method of demo_needed.yaml's grid")
    p.add_argument("--steps", type=int, default=3, help="train: steps per run, the first not counted")
    p.add_argument("--out", metavar="FILE.json", help="write the figures to this JSON file (atomically)")
    p.set_defaults(func=_cmd_trees)


def _common(p: argparse.ArgumentParser, batch: bool = True) -> None:
    p.add_argument("--quick", action="store_true", help="tiny sizes, a few iterations (what the tests run)")
    p.add_argument("--methods", nargs="+", metavar="NAME", help="methods to bench (default: see the command)")
    p.add_argument("--size", choices=["tiny", "small", "n1.5"], help="backbone size (default: small)")
    if batch:
        p.add_argument("--batch-size", type=int, help="samples per training step (default: 8; quick: 2)")
    p.add_argument("--warmup", type=int, help="untimed rounds before timing")
    p.add_argument("--iters", type=int, help="timed rounds (the median is reported)")
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu", help="where to run (default: cpu)")
    p.add_argument("--work-dir", help="keep datasets and caches here (default: a temporary directory)")
    p.add_argument("--out", metavar="FILE.json", help="write the figures to this JSON file (atomically)")


def add_bench_command(parent: SubParsers) -> None:
    """``dcvla bench train|infer|data|eval|serve|profile|peer|trees [--quick] [--out FILE.json]``."""
    bench = add_group(
        parent,
        "bench",
        help="performance benches (docs/performance.md)",
        dest="bench_command",
        metavar="BENCH",
    )
    p = add_command(bench, "train", help="training-step samples/s, memory, bf16/fp32, vs no_demo, MFU")
    _common(p)
    p.set_defaults(func=_cmd_train)
    p = add_command(bench, "infer", help="action-chunk latency, demo cached vs recomputed, vs no_demo")
    _common(p, batch=False)
    p.set_defaults(func=_cmd_infer)
    p = add_command(bench, "data", help="loader samples/s vs the step's consumption; demo-cache hit vs miss")
    _common(p)
    p.add_argument("--batches", type=int, default=8, help="timed loader batches (default: 8)")
    p.set_defaults(func=_cmd_data)
    p = add_command(
        bench, "profile", help="torch.profiler of one method's training step: self time per op, fp32 and bf16"
    )
    p.add_argument("--quick", action="store_true", help="tiny sizes (what the tests run)")
    p.add_argument("--method", default="no_demo", help="method to profile (default: no_demo)")
    p.add_argument("--size", choices=["tiny", "small", "n1.5"], help="backbone size (default: small)")
    p.add_argument("--batch-size", type=int, help="samples per training step (default: 8)")
    p.add_argument("--steps", type=int, default=3, help="profiled steps per precision (default: 3)")
    p.add_argument("--by-shape", action="store_true", help="group by op and input shapes")
    p.add_argument("--rows", type=int, default=25, help="table rows (default: 25)")
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu", help="where to run (default: cpu)")
    p.add_argument("--work-dir", help="keep datasets and caches here (default: a temporary directory)")
    p.add_argument("--out", metavar="FILE.json", help="write the table to this JSON file (atomically)")
    p.set_defaults(func=_cmd_profile)
    p = add_command(
        bench, "eval", help="dcvla eval's env steps/s with 1 vs 2 worker processes (batched inference)"
    )
    p.add_argument("--quick", action="store_true", help="tiny sizes, one round (what the tests run)")
    p.add_argument("--size", choices=["tiny", "small"], help="backbone size of the policy (default: small)")
    p.add_argument("--eval-seeds", type=int, help="episodes per round (default 4)")
    p.add_argument("--rounds", type=int, help="rounds per worker count (default 2; the median is reported)")
    p.add_argument("--max-steps", type=int, help="step limit of every episode (default 96)")
    p.add_argument("--work-dir", help="keep the benchmark and the run here (default: a temporary directory)")
    p.add_argument("--out", metavar="FILE.json", help="write the figures to this JSON file (atomically)")
    p.set_defaults(func=_cmd_eval)
    p = add_command(
        bench,
        "serve",
        help="dcvla serve's round trip through openpi-client vs in-process inference; throughput",
    )
    _common(p, batch=False)
    p.add_argument(
        "--clients", type=int, help="concurrent clients of the throughput phase (default 4; quick 2)"
    )
    p.add_argument(
        "--requests", type=int, help="requests per client per throughput round (default 8; quick 3)"
    )
    p.set_defaults(func=_cmd_serve)
    _add_peer(bench)
    _add_trees(bench)
