"""``dcvla run FILE``: train and evaluate every run of an experiment file's grid, then print its table."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from framework.core.cli import SubParsers, add_command
from framework.core.errors import InvalidInputError


def add_run_command(parent: SubParsers) -> None:
    """``dcvla run FILE``."""
    p = add_command(
        parent,
        "run",
        help="train then evaluate every run of a grid (finished runs are skipped) and print its table",
    )
    p.add_argument("file", help="experiment file (YAML), usually with a grid: and a table: block")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override for every run")
    p.add_argument(
        "--dry-run", action="store_true", help="list the runs, their state and commands; run nothing"
    )
    p.add_argument("--executor", choices=["local", "slurm"], default="local", help="where the runs go")
    p.add_argument("--jobs", type=int, default=1, help="runs at once (local: processes; slurm: array limit)")
    p.add_argument("--only", action="append", default=[], metavar="NAME", help="run only these runs")
    slurm = p.add_argument_group("slurm (--executor slurm, through submitit)")
    slurm.add_argument("--slurm-folder", default="outputs/slurm/%j", help="submitit logs (%%j: job id)")
    slurm.add_argument("--partition", help="SLURM partition")
    slurm.add_argument("--timeout-min", type=int, default=24 * 60, help="time limit of each run, minutes")
    slurm.add_argument("--gpus-per-node", type=int, default=1, help="GPUs of each run (per node)")
    slurm.add_argument(
        "--nodes",
        type=int,
        default=1,
        help="nodes of each run in the sbatch + torchrun script that --dry-run prints (submitit: 1 process)",
    )
    slurm.add_argument("--cpus-per-task", type=int, default=8, help="CPU cores of each run")
    slurm.add_argument("--mem-gb", type=int, default=64, help="memory of each run, GB")
    p.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    from framework.runs.plan import check_frozen_weights, job_state, plan_runs, random_frozen

    if args.jobs < 1:
        raise InvalidInputError(f"--jobs: must be >= 1, got {args.jobs}")
    runs, jobs = plan_runs(args.file, args.set)
    if args.only:
        unknown = sorted(set(args.only) - {j.name for j in jobs})
        if unknown:
            raise InvalidInputError(f"--only: {args.file} has no run(s) {unknown}")
        jobs = [j for j in jobs if j.name in args.only]
        runs = [r for r in runs if r.name in args.only]
    states = {job.name: job_state(job) for job in jobs}
    unweighted = random_frozen(runs)
    print(f"{args.file}: {len(jobs)} run(s)")
    for job in jobs:
        print(f"  [{states[job.name]:>7}] {job.name}")
        if job.name in unweighted:
            fields = ", method.".join(unweighted[job.name])
            print(f"            RANDOM FROZEN ENCODER (refused): method.{fields}")
        if args.dry_run:
            for command in job.commands():
                print(f"            {command}")
    if args.dry_run:
        if args.executor == "slurm":
            _print_sbatch(args, jobs)
        return 0
    check_frozen_weights(args.file, [r for r in runs if states[r.name] != "done"])
    todo = [job for job in jobs if states[job.name] != "done"]
    skipped = len(jobs) - len(todo)
    if args.executor == "slurm":
        return _submit(args, todo)
    from framework.runs.execute import prepare_data_job, run_local

    if todo:
        print(f"preparing data for {len(todo)} run(s) ({skipped} finished, skipped)")
        prepare_data_job(args.file, args.set)
    start = time.perf_counter()

    def report(result) -> None:
        mark = "ok    " if result.ok else f"FAILED ({result.stage}, exit {result.returncode})"
        print(
            f"  {mark} {result.name} in {result.seconds / 60:.1f} min  (log: {result.log_path})", flush=True
        )

    results = run_local(todo, args.jobs, on_done=report)
    failed = [r for r in results if not r.ok]
    print(
        f"{len(results) - len(failed)} run(s) done, {skipped} skipped (finished), {len(failed)} failed "
        f"in {(time.perf_counter() - start) / 60:.1f} min"
    )
    for result in failed:
        print(f"  failed: {result.name} ({result.stage}); see {result.log_path}", file=sys.stderr)
    _print_table(args.file, jobs)
    return 1 if failed else 0


def _print_table(file: str, jobs: list) -> None:
    """Write the file's table next to its runs (``table.md`` + plots) and print it."""
    from framework.results.cli import write_table

    out = Path(jobs[0].run_dir).parent / "table.md" if jobs else None
    if out is None:
        return
    text, messages = write_table(file, "md", out)
    print()
    print(text)
    for message in messages:
        print(message)
    videos = sorted({str(p.parent) for job in jobs for p in Path(job.run_dir).glob("eval/videos/*.mp4")})
    for folder in videos:
        print(f"videos: {folder}")


def _print_sbatch(args: argparse.Namespace, jobs: list) -> None:
    """Print each run's sbatch + torchrun script (``--executor slurm --dry-run``)."""
    from framework.runs.sbatch import SlurmResources, sbatch_script

    if args.nodes < 1 or args.gpus_per_node < 1:
        raise InvalidInputError(
            f"--nodes and --gpus-per-node: must be >= 1, got {args.nodes} and {args.gpus_per_node}"
        )
    resources = SlurmResources(
        nodes=args.nodes,
        gpus_per_node=args.gpus_per_node,
        cpus_per_task=args.cpus_per_task,
        mem_gb=args.mem_gb,
        timeout_min=args.timeout_min,
        partition=args.partition,
        folder=str(Path(args.slurm_folder).parent),
    )
    print(
        f"\nsubmitit (without --dry-run) submits the runs as a job array, one process each; for "
        f"{args.nodes} node(s) x {args.gpus_per_node} GPU(s) per run, `sbatch` these scripts instead:"
    )
    for job in jobs:
        print(f"\n# --- {job.name}: sbatch script ---")
        print(sbatch_script(job, resources), end="")


def _submit(args: argparse.Namespace, todo: list) -> int:
    from framework.runs.execute import submit_slurm

    if not todo:
        print("every run is finished; nothing to submit")
        return 0
    slurm = {
        "timeout_min": args.timeout_min,
        "gpus_per_node": args.gpus_per_node,
        "cpus_per_task": args.cpus_per_task,
        "mem_gb": args.mem_gb,
    }
    if args.partition:
        slurm["slurm_partition"] = args.partition
    data_job, array = submit_slurm(args.file, args.set, todo, Path(args.slurm_folder), args.jobs, slurm)
    print(f"submitted data job {data_job.job_id} and {len(array)} run(s) depending on it:")
    for job, handle in zip(todo, array, strict=True):
        print(f"  {handle.job_id}  {job.name}  (log: {job.log_path})")
    print(f"rerun `dcvla run {args.file}` when they are done to print the table")
    return 0
