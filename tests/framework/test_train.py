"""Training loop: run directory contents, resume equality, SIGTERM checkpointing, non-finite loss."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml
from safetensors.torch import load_file

from framework.config.loader import load_experiment
from framework.core.errors import DatasetError, InvalidInputError, NonFiniteLossError
from framework.policy import Policy
from framework.rundir.checkpoint import latest_checkpoint
from framework.rundir.layout import read_status
from framework.training.loop import train
from tests.helpers import REPO, write_experiment


def _weights(run_dir: Path) -> dict[str, torch.Tensor]:
    return load_file(str(latest_checkpoint(run_dir) / "model.safetensors"))


def test_run_directory_contents(tmp_path, tiny_datasets) -> None:
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets)
    (run,) = load_experiment(exp)
    result = train(run, tmp_path / "run", command="dcvla train x", progress=False)
    run_dir = tmp_path / "run"
    assert result.step == 12 and result.checkpoint == run_dir / "checkpoints" / "step_00000012"
    assert {"config.yaml", "run.json", "normalizer.json", "status.json", "metrics.jsonl", "metrics.png"} <= {
        p.name for p in run_dir.iterdir()
    }
    info = json.loads((run_dir / "run.json").read_text())
    assert info["command"] == "dcvla train x" and "git_commit" in info
    lines = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in lines] == list(range(1, 13))
    assert {"loss", "loss/act", "lr", "grad_norm", "samples_per_s"} <= set(lines[0])
    assert read_status(run_dir)["state"] == "finished"
    ckpt = sorted(p.name for p in (run_dir / "checkpoints").glob("step_*"))
    assert ckpt == ["step_00000008", "step_00000012"]  # keep_checkpoints=2
    meta = json.loads((result.checkpoint / "meta.json").read_text())
    assert meta["action_dim"] == 7 and set(meta["normalizer"]["features"]) == {"observation.state", "action"}

    # The same run again is recognised as finished and not retrained.
    before = (run_dir / "metrics.jsonl").read_text()
    again = train(run, run_dir, progress=False)
    assert again.step == 12 and (run_dir / "metrics.jsonl").read_text() == before

    # A different config in the same directory is refused without --resume.
    (other,) = load_experiment(exp, ["train.steps=20"])
    with pytest.raises(InvalidInputError, match="--resume"):
        train(other, run_dir, progress=False)
    with pytest.raises(InvalidInputError, match="config differs"):
        train(other, run_dir, resume=True, progress=False)


def _wait_for_step(metrics: Path, step: int, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"training exited early with {proc.returncode}: {proc.stderr.read()}")
        if metrics.is_file() and any(json.loads(x)["step"] >= step for x in metrics.read_text().splitlines()):
            return
        time.sleep(0.05)
    raise AssertionError(f"step {step} not reached in {timeout} s")


def test_sigterm_checkpoints_and_resume_matches_uninterrupted(tmp_path, tiny_datasets) -> None:
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=80, checkpoint_every=1000)
    (run,) = load_experiment(exp)

    interrupted = tmp_path / "interrupted"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "framework.cli",
            "train",
            str(exp),
            "--out",
            str(interrupted),
            "--no-progress",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    try:
        _wait_for_step(interrupted / "metrics.jsonl", 3, proc)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "resume with" in stderr and "Traceback" not in stderr
    status = read_status(interrupted)
    stopped_at = status["step"]
    assert status["state"] == "interrupted" and 3 <= stopped_at < 80
    assert latest_checkpoint(interrupted).name == f"step_{stopped_at:08d}"

    resumed = train(run, interrupted, resume=True, progress=False)
    assert resumed.step == 80
    steps = [json.loads(x)["step"] for x in (interrupted / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, 81)), "metrics lost or duplicated across the resume"

    straight = tmp_path / "straight"
    train(run, straight, progress=False)
    a, b = _weights(interrupted), _weights(straight)
    assert a.keys() == b.keys()
    different = [k for k in a if not torch.equal(a[k], b[k])]
    assert not different, f"resumed weights differ from the uninterrupted run in {different[:5]}"


def test_non_finite_loss_stops_and_keeps_last_checkpoint(tmp_path, tiny_datasets, monkeypatch) -> None:
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, checkpoint_every=3)
    (run,) = load_experiment(exp)
    original = Policy.forward
    calls = {"n": 0}

    def poisoned(self, batch, generator=None, **kwargs):
        out = original(self, batch, generator, **kwargs)
        calls["n"] += 1
        if calls["n"] == 5:
            out.total = out.total * float("nan")
        return out

    monkeypatch.setattr(Policy, "forward", poisoned)
    run_dir = tmp_path / "run"
    with pytest.raises(NonFiniteLossError, match="non-finite loss at step 5"):
        train(run, run_dir, progress=False)
    assert read_status(run_dir)["state"] == "failed"
    ckpt = latest_checkpoint(run_dir)
    assert ckpt.name == "step_00000003"
    weights = load_file(str(ckpt / "model.safetensors"))
    assert all(torch.isfinite(v).all() for v in weights.values())


def _children(pid: int) -> list[int]:
    """The pids of a process's direct children (Linux /proc)."""
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(c) for c in (task / "children").read_text().split()]
    return found


def _sigterm_training_with_a_worker(
    tmp_path: Path, tiny_datasets, send
) -> tuple[subprocess.Popen, str, Path]:
    """Start `dcvla train` with one DataLoader worker, call ``send(proc)`` at step 3, wait for the exit."""
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=400, checkpoint_every=1000)
    raw = yaml.safe_load(exp.read_text())
    raw["data"]["num_workers"] = 1
    exp.write_text(yaml.safe_dump(raw))
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    command = [sys.executable, "-m", "framework.cli", "train", str(exp), "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
        start_new_session=True,
    )  # fmt: skip
    try:
        _wait_for_step(out / "metrics.jsonl", 3, proc)
        send(proc)
        _, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    return proc, stderr, out


def test_sigterm_to_the_process_group_with_loader_workers_still_checkpoints(tmp_path, tiny_datasets) -> None:
    """`kill -- -PGID` signals the main process's group."""
    proc, stderr, out = _sigterm_training_with_a_worker(
        tmp_path, tiny_datasets, lambda p: os.killpg(p.pid, signal.SIGTERM)
    )
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "Traceback" not in stderr
    status = read_status(out)
    assert status["state"] == "interrupted"
    assert latest_checkpoint(out).name == f"step_{status['step']:08d}"


def test_sigterm_to_every_process_with_loader_workers_still_checkpoints(tmp_path, tiny_datasets) -> None:
    """SLURM's time limit (or `pkill -f "dcvla train"`) signals every process, the DataLoader worker too.

    The worker is signalled first, the worst order: a worker that died of it made the main process raise
    "DataLoader worker (pid ...) is killed by signal: Terminated" before its checkpoint.
    """

    def every_process(p: subprocess.Popen) -> None:
        workers = _children(p.pid)
        assert workers, "the training has no DataLoader worker to signal"
        for pid in workers:
            os.kill(pid, signal.SIGTERM)
        time.sleep(0.5)  # the worker has had its signal before the main process gets one
        p.send_signal(signal.SIGTERM)

    proc, stderr, out = _sigterm_training_with_a_worker(tmp_path, tiny_datasets, every_process)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "Traceback" not in stderr
    status = read_status(out)
    assert status["state"] == "interrupted" and status["message"] == "SIGTERM"
    assert latest_checkpoint(out).name == f"step_{status['step']:08d}"


def test_dataset_error_while_preparing_data_leaves_status_failed(tmp_path, tiny_datasets) -> None:
    """A damaged data file found while building the training data: "failed" with the file, not "running"."""
    import shutil

    robot, demo = tiny_datasets
    damaged = tmp_path / "robot"
    shutil.copytree(robot, damaged)
    parquet = damaged / "data/chunk-000/file-000.parquet"
    parquet.write_bytes(parquet.read_bytes()[:200])  # truncated: the footer is gone
    exp = write_experiment(tmp_path / "exp.yaml", (damaged, demo))
    (run,) = load_experiment(exp)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "status.json").write_text(json.dumps({"state": "running", "step": 0}))  # a killed attempt
    with pytest.raises(DatasetError) as info:
        train(run, run_dir, progress=False)
    status = read_status(run_dir)
    assert status["state"] == "failed" and status["step"] == 0
    assert status["message"] == str(info.value)
    assert status["message"].startswith(f"{parquet}: ") and "truncated or corrupt" in status["message"]


def test_dataset_error_mid_training_leaves_status_failed(tmp_path, monkeypatch) -> None:
    """GR00T v2 videos of 2 frames for episodes of 10 and 12 rows: the first batch that samples a later row
    fails, after "running" was written; the status ends "failed" naming the video."""
    import numpy as np

    import framework.rundir.layout as layout
    import framework.training.loop as loop
    from framework.data.video import encode_video
    from tests.data.test_gr00t_v2 import write_gr00t_dataset

    root = write_gr00t_dataset(tmp_path / "v2")
    videos = root / "videos/chunk-000/observation.images.left_view"
    for episode in (0, 1):
        two_frames = np.zeros((2, 32, 32, 3), np.uint8)
        encode_video(videos / f"episode_{episode:06d}.mp4", two_frames, 20, codec="h264")
    config = {
        "name": "short_video",
        "output_dir": str(tmp_path / "outputs"),
        "backbone": {"type": "gr00t_n15", "size": "tiny", "tune_llm": True},
        "method": {"type": "no_demo"},
        "data": {
            "dataset": str(root),
            "num_workers": 0,
            "cameras": ["observation.images.left_view"],
            "state_key": "observation.state",
            "action_key": "action",
        },
        "train": {"steps": 40, "batch_size": 2, "warmup_steps": 0, "checkpoint_every": 100, "device": "cpu"},
    }
    exp = tmp_path / "exp.yaml"
    exp.write_text(yaml.safe_dump(config, sort_keys=False))
    (run,) = load_experiment(exp)
    states: list[str] = []

    def recording(run_dir, state, step, message=""):
        states.append(state)
        original(run_dir, state, step, message)

    original = layout.write_status
    monkeypatch.setattr(layout, "write_status", recording)
    monkeypatch.setattr(loop, "write_status", recording)
    run_dir = tmp_path / "run"
    with pytest.raises(DatasetError):
        train(run, run_dir, progress=False)
    status = read_status(run_dir)
    assert states == ["running", "failed"]
    assert status["state"] == "failed" and 0 <= status["step"] < 40
    assert re.match(rf"{re.escape(str(videos))}/episode_00000[01].mp4: episode [01], ", status["message"])
    assert "no frame within" in status["message"]
