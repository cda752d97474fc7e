"""Running the jobs of a grid: one job (train then evaluate, in subprocesses), a local pool, SLURM arrays.

Each job runs its two commands as child processes of this interpreter, appending their output to the run's
``run.log``, so a crash (or a MuJoCo abort) of one run never takes the others down. The local executor keeps
``jobs`` of them going at once and splits the machine's cores between them (``OMP_NUM_THREADS``); the SLURM
executor submits them as one job array through submitit, after a first job that generates the benchmark
datasets the runs share.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from framework.rundir.layout import mark_failed_if_running
from framework.runs.plan import RunJob, python_argv


@dataclass(frozen=True)
class JobResult:
    """How one job ended."""

    name: str  # run name
    ok: bool  # both commands exited with 0
    stage: str  # "eval" when ok, else the stage that failed ("train" or "eval")
    returncode: int  # exit code of the last command run
    seconds: float  # wall time of the job
    log_path: str  # where its output is


def run_job(job: RunJob, threads: int | None = None) -> JobResult:
    """Train then evaluate one run, each in a child process; output appended to ``job.log_path``.

    Args:
        job: The job.
        threads: ``OMP_NUM_THREADS`` / torch threads of the children (None: inherit).

    Returns:
        The result (a failing stage stops the job; the log says why). A training child that exits
        non-zero and leaves ``status.json`` at "running" (killed before it could record its failure, e.g.
        by the out-of-memory killer) has it rewritten to "failed" with the exit code and the log.
    """
    start = time.perf_counter()
    job.run_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    if threads is not None:
        env["OMP_NUM_THREADS"] = env["MKL_NUM_THREADS"] = str(threads)
    code, failed_stage = 0, "eval"
    with open(job.log_path, "a", encoding="utf-8") as log:
        for stage, argv in (("train", job.train_argv), ("eval", job.eval_argv)):
            log.write(f"\n=== {time.strftime('%Y-%m-%d %H:%M:%S')} dcvla {' '.join(argv)}\n")
            log.flush()
            code = subprocess.run(
                python_argv(argv), stdout=log, stderr=subprocess.STDOUT, env=env, check=False
            ).returncode
            if code != 0:
                failed_stage = stage
                if stage == "train":
                    why = f"dcvla train exited with code {code} before recording why; see {job.log_path}"
                    mark_failed_if_running(job.run_dir, why)
                break
    return JobResult(job.name, code == 0, failed_stage, code, time.perf_counter() - start, str(job.log_path))


def run_local(
    jobs: Sequence[RunJob],
    parallel: int = 1,
    on_done: Callable[[JobResult], None] | None = None,
) -> list[JobResult]:
    """Run jobs on this machine, ``parallel`` at a time, each with its share of the CPU cores.

    Args:
        jobs: The jobs.
        parallel: Jobs running at once.
        on_done: Called with each result as it comes (progress display).

    Returns:
        The results, in the order of ``jobs``.
    """
    threads = max(1, (os.cpu_count() or 1) // max(1, parallel))
    results: dict[str, JobResult] = {}
    with ThreadPoolExecutor(max_workers=max(1, parallel)) as pool:
        futures = {pool.submit(run_job, job, threads): job for job in jobs}
        for future in as_completed(futures):
            result = future.result()
            results[result.name] = result
            if on_done is not None:
                on_done(result)
    return [results[job.name] for job in jobs]


def prepare_data_job(file: str, overrides: Sequence[str]) -> list[str]:
    """Generate (or check) every dataset the file's runs read; returns their paths (a SLURM job body)."""
    from framework.config.loader import load_experiment
    from framework.training.data import ensure_dataset

    done: list[str] = []
    for run in load_experiment(file, overrides):
        if run.config.data.dataset not in done:
            ensure_dataset(run.config)
            done.append(run.config.data.dataset)
    return done


def submit_slurm(
    file: str,
    overrides: Sequence[str],
    jobs: Sequence[RunJob],
    folder: Path,
    parallel: int | None,
    slurm: dict[str, Any],
    cluster: str | None = None,
) -> tuple[Any, list[Any]]:
    """Submit the data job and then the runs as one SLURM job array depending on it (submitit).

    Args:
        file: The experiment file.
        overrides: Its ``--set`` values.
        jobs: The runs to submit.
        folder: submitit's log folder (``%j`` is replaced by the job id).
        parallel: Array tasks running at once (None: no limit).
        slurm: submitit parameters (``slurm_partition``, ``timeout_min``, ``gpus_per_node``, ...).
        cluster: submitit cluster (None: SLURM when available; ``"debug"`` runs the jobs in this process).

    Returns:
        The data job and the array's jobs.
    """
    import submitit

    executor = submitit.AutoExecutor(folder=str(folder), cluster=cluster)
    executor.update_parameters(name="dcvla-data", **slurm)
    data_job = executor.submit(prepare_data_job, file, list(overrides))
    array = dict(slurm)
    extra = dict(array.pop("slurm_additional_parameters", {}) or {})
    extra["dependency"] = f"afterok:{data_job.job_id}"
    executor.update_parameters(
        name="dcvla-run",
        slurm_array_parallelism=parallel or len(jobs),
        slurm_additional_parameters=extra,
        **array,
    )
    with executor.batch():
        array_jobs = [executor.submit(run_job, job) for job in jobs]
    return data_job, array_jobs
