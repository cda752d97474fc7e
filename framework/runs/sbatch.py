"""An sbatch script per run: ``srun torchrun`` over the job's nodes, then ``dcvla eval`` on the first.

``dcvla run FILE --executor slurm --dry-run`` prints it for each run, for clusters where a run spans several
GPUs or nodes (submitit's array runs each run as one process). SLURM sends SIGTERM to every task ahead of
the time limit (``--signal``); torchrun forwards it to its workers, which agree on the step, checkpoint and
exit; the next submission of the same script resumes (``--resume`` is in the train command).
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass

from framework.runs.plan import RunJob

RDZV_PORT = 29500  # the c10d rendezvous port on the first node
SIGNAL_LEAD_S = 120  # SLURM sends SIGTERM this many seconds before the time limit


@dataclass(frozen=True)
class SlurmResources:
    """What each run asks SLURM for."""

    nodes: int = 1  # nodes of one run (one torchrun agent per node)
    gpus_per_node: int = 1  # GPUs per node = training processes per node
    cpus_per_task: int = 8  # CPU cores per node's task
    mem_gb: int = 64  # memory per node, GB
    timeout_min: int = 24 * 60  # time limit, minutes
    partition: str | None = None  # SLURM partition (None: the cluster's default)
    folder: str = "outputs/slurm"  # where the job's output file goes


def torchrun_safe(argv: tuple[str, ...]) -> list[str]:
    """``dcvla train`` arguments that torchrun's own parser leaves alone.

    torchrun reads every ``--x`` argument, also after the script, as a possible abbreviation of its own
    options (Python's argparse): ``--run`` is ambiguous with its ``--run-path`` and stops it. ``dcvla
    train`` also spells that option ``--grid-run``.
    """
    return ["--grid-run" if a == "--run" else a for a in argv]


def sbatch_script(job: RunJob, resources: SlurmResources) -> str:
    """The sbatch script that trains ``job`` with ``srun torchrun`` and then evaluates it.

    Args:
        job: The run (its train and eval arguments).
        resources: Nodes, GPUs, CPUs, memory, time limit and partition.

    Returns:
        The script's text (submit it with ``sbatch``).
    """
    hours, minutes = divmod(resources.timeout_min, 60)
    lines = [
        "#!/bin/bash",
        f"#SBATCH --job-name=dcvla-{job.name}",
        f"#SBATCH --nodes={resources.nodes}",
        "#SBATCH --ntasks-per-node=1",
        f"#SBATCH --gpus-per-node={resources.gpus_per_node}",
        f"#SBATCH --cpus-per-task={resources.cpus_per_task}",
        f"#SBATCH --mem={resources.mem_gb}G",
        f"#SBATCH --time={hours:02d}:{minutes:02d}:00",
        f"#SBATCH --signal=TERM@{SIGNAL_LEAD_S}",
        f"#SBATCH --output={resources.folder}/%j.out",
    ]
    if resources.partition:
        lines.append(f"#SBATCH --partition={resources.partition}")
    torchrun = [
        "torchrun",
        "--nnodes",
        '"$SLURM_NNODES"',
        "--nproc_per_node",
        str(resources.gpus_per_node),
        "--rdzv_id",
        '"$SLURM_JOB_ID"',
        "--rdzv_backend",
        "c10d",
        "--rdzv_endpoint",
        f'"$head:{RDZV_PORT}"',
        "-m",
        "framework.cli",
        *(shlex.quote(a) for a in torchrun_safe(job.train_argv)),
    ]
    lines += [
        "set -euo pipefail",
        'head=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)',
        f"export OMP_NUM_THREADS={max(1, resources.cpus_per_task // resources.gpus_per_node)}",
        "srun " + " ".join(torchrun),
        "python -m framework.cli " + shlex.join(job.eval_argv),
    ]
    return "\n".join(lines) + "\n"
