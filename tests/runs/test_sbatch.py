"""``dcvla run --executor slurm --dry-run`` prints an sbatch + torchrun script per run."""

from __future__ import annotations

import shlex
import shutil
import subprocess
from pathlib import Path

from framework.cli import main

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"
RUN = "table1/method=seetraceact,split=category_balanced,demos=cross"


def _script(capsys, *extra: str) -> str:
    argv = ["run", str(EXPERIMENTS / "table1.yaml"), "--only", RUN, "--executor", "slurm", "--dry-run"]
    assert main([*argv, *extra]) == 0
    out = capsys.readouterr().out
    assert "# --- " in out, out
    return out.split(f"# --- {RUN}: sbatch script ---\n", 1)[1]


def test_slurm_dry_run_prints_a_torchrun_script_torchrun_accepts(capsys) -> None:
    script = _script(
        capsys, "--nodes", "2", "--gpus-per-node", "4", "--partition", "gpu", "--timeout-min", "90"
    )
    lines = script.splitlines()
    assert lines[0] == "#!/bin/bash"
    for directive in (
        "--nodes=2",
        "--gpus-per-node=4",
        "--partition=gpu",
        "--time=01:30:00",
        "--signal=TERM@120",
    ):
        assert f"#SBATCH {directive}" in lines, script
    if shutil.which("bash"):  # the script parses as bash
        subprocess.run(["bash", "-n"], input=script, text=True, check=True)
    (srun,) = [line for line in lines if line.startswith("srun ")]
    argv = shlex.split(srun.replace('"$SLURM_NNODES"', "2").replace('"$SLURM_JOB_ID"', "7"))
    argv = [a.replace("$head", "node1") for a in argv]
    assert argv[:2] == ["srun", "torchrun"]
    import torch.distributed.run as distributed_run  # torchrun's own parser reads the launch options

    args = distributed_run.get_args_parser().parse_args(argv[2:])
    assert (args.nnodes, args.nproc_per_node, args.rdzv_backend) == ("2", "4", "c10d")
    assert args.rdzv_endpoint == "node1:29500" and args.module and args.training_script == "framework.cli"
    train = args.training_script_args
    assert train[0] == "train" and "--resume" in train and train[train.index("--grid-run") + 1] == RUN
    assert any(line.startswith("python -m framework.cli eval ") for line in lines)
    from framework.cli import build_parser

    assert build_parser().parse_args(train).run == RUN  # dcvla train reads the run it names


def test_slurm_dry_run_refuses_zero_nodes(capsys) -> None:
    argv = ["run", str(EXPERIMENTS / "table1.yaml"), "--only", RUN, "--executor", "slurm", "--dry-run"]
    assert main([*argv, "--nodes", "0"]) == 2
    assert "--nodes and --gpus-per-node: must be >= 1, got 0 and 1" in capsys.readouterr().err
