"""SIGKILL while a checkpoint is written: the previous one stays loadable and ``--resume`` finishes the run.

A child process trains with a hook that sends itself SIGKILL in the middle of
``framework.rundir.checkpoint.save_checkpoint`` for step 8 (checkpoints every 4 steps): either after the
weights and training state are in the hidden temporary directory (before ``meta.json`` and the rename),
or after the rename but before ``latest`` is replaced.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from framework.cli import main
from framework.rundir.checkpoint import latest_checkpoint, load_checkpoint
from tests.helpers import REPO, write_experiment

_CHILD = """
import os, signal, sys
import torch
import framework.rundir.checkpoint as ckpt
from framework.cli import main

where, target = sys.argv[1], "step_00000008"
if where == "temp_files":  # the weights and training state of step 8 are written, meta.json is not
    real_save = torch.save
    def save(obj, path, *args, **kwargs):
        real_save(obj, path, *args, **kwargs)
        if f".{target}." in str(path):
            os.kill(os.getpid(), signal.SIGKILL)
    ckpt.torch.save = save
else:  # step 8 is renamed into place, `latest` still names step 4
    real_write = ckpt.atomic_write_text
    def write(path, text):
        if text.strip() == target:
            os.kill(os.getpid(), signal.SIGKILL)
        real_write(path, text)
    ckpt.atomic_write_text = write
sys.exit(main(sys.argv[2:]))
"""


def _weights(run_dir: Path) -> dict[str, torch.Tensor]:
    return load_file(str(latest_checkpoint(run_dir) / "model.safetensors"))


@pytest.mark.parametrize("where", ["temp_files", pytest.param("before_latest", marks=pytest.mark.slow)])
def test_sigkill_during_checkpoint_keeps_previous_and_resume_finishes(tmp_path, tiny_datasets, where) -> None:
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=12, checkpoint_every=4)
    run_dir = tmp_path / "killed"
    argv = ["train", str(exp), "--out", str(run_dir), "--no-progress"]
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, where, *argv],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        cwd=tmp_path,
        timeout=300,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr

    root = run_dir / "checkpoints"
    assert (root / "latest").read_text().strip() == "step_00000004"
    hidden = [p.name for p in root.iterdir() if p.name.startswith(".step_00000008.")]
    assert bool(hidden) == (where == "temp_files")  # the half-written one is there, under a hidden name
    previous = latest_checkpoint(run_dir)
    assert previous == root / "step_00000004"
    loaded = load_checkpoint(previous)
    assert loaded.step == 4 and loaded.training_state["samples_consumed_per_process"] == 16

    assert main([*argv, "--resume"]) == 0
    assert latest_checkpoint(run_dir) == root / "step_00000012"
    assert not [p for p in root.iterdir() if p.name.startswith(".")], "stale temporary checkpoints left"
    steps = [json.loads(x)["step"] for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, 13)), "metrics lost or duplicated across the kill and resume"

    straight = tmp_path / "straight"
    assert main(["train", str(exp), "--out", str(straight), "--no-progress"]) == 0
    a, b = _weights(run_dir), _weights(straight)
    assert a.keys() == b.keys()
    different = [k for k in a if not torch.equal(a[k], b[k])]
    assert not different, f"resumed weights differ from the uninterrupted run in {different[:5]}"
    last = [json.loads((d / "metrics.jsonl").read_text().splitlines()[-1]) for d in (run_dir, straight)]
    assert last[0]["loss"] == last[1]["loss"]
