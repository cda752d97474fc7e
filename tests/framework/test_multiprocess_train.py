"""Two-process CPU training (gloo) under torchrun and accelerate launch, against one process.

Kept out of the default run (the ``multiprocess`` marker; docs/training.md gives the command):
2 processes x batch B/2 log the loss curve of 1 process x batch B, only rank 0 writes the run directory,
SIGTERM to the launcher checkpoints every rank at the same step, ``--resume`` continues it, and the demo
features are encoded once, not once per rank.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml
from safetensors.torch import load_file

from framework.rundir.checkpoint import latest_checkpoint
from framework.rundir.layout import read_status
from methods.vid2robot.config import Vid2RobotConfig
from tests.helpers import REPO, write_experiment

pytestmark = [pytest.mark.multiprocess, pytest.mark.timeout(3600)]  # launches take minutes on a busy CPU

BIN = Path(sys.executable).parent
STEPS = 6  # optimizer steps of the compared runs
DEMO_STEPS = 12  # optimizer steps of the interrupted and resumed run
LOSS_TOLERANCE = 1e-4  # max |loss(1 x B) - loss(2 x B/2)| per logged step: float reduce order only
ENCODED = "encoding "  # the log line of a demo-feature cache miss (framework.data.method_samples)


def _env(cache: Path) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "DCVLA_CACHE_DIR": str(cache)}
    env["TORCH_ELASTIC_SHUTDOWN_TIMEOUT"] = "600"  # a loaded machine may need long to write the checkpoint
    return env


def _train_argv(exp: Path, out: Path, *extra: str) -> list[str]:
    return ["-m", "framework.cli", "train", str(exp), "--out", str(out), "--no-progress", *extra]


def _torchrun(exp: Path, out: Path, *extra: str) -> list[str]:
    return [str(BIN / "torchrun"), "--nproc_per_node", "2", *_train_argv(exp, out, *extra)]


def _accelerate(exp: Path, out: Path, *extra: str) -> list[str]:
    # --multi_gpu selects torch's launcher (2 processes); train.device: cpu makes them CPU/gloo processes
    launch = [str(BIN / "accelerate"), "launch", "--multi_gpu", "--num_processes", "2", "--num_machines", "1"]
    return [*launch, "--mixed_precision", "no", "--dynamo_backend", "no", *_train_argv(exp, out, *extra)]


def _run(argv: list[str], cwd: Path, cache: Path) -> tuple[subprocess.CompletedProcess, float]:
    start = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True, env=_env(cache), cwd=cwd, timeout=3000)
    assert done.returncode == 0, done.stderr[-4000:]
    return done, time.perf_counter() - start


def _losses(run_dir: Path) -> list[tuple[int, float]]:
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    return [(json.loads(x)["step"], json.loads(x)["loss"]) for x in lines]


def _only_rank0_wrote(run_dir: Path, steps: list[int]) -> None:
    names = sorted(p.name for p in (run_dir / "checkpoints").iterdir())
    assert names == ["latest", *(f"step_{s:08d}" for s in steps)], names  # no half-written .step_* left
    assert [s for s, _ in _losses(run_dir)] == list(range(1, steps[-1] + 1)), "metrics lines duplicated"


@pytest.fixture(scope="module")
def curves(tmp_path_factory, tiny_datasets) -> dict[str, object]:
    """One process x batch 4, then torchrun 2 processes x batch 2, same file and seed."""
    root = tmp_path_factory.mktemp("multiprocess")
    exp = write_experiment(
        root / "exp.yaml", tiny_datasets, steps=STEPS, checkpoint_every=3, scheduler="constant"
    )
    _, one_s = _run([sys.executable, *_train_argv(exp, root / "one")], root, root / "cache1")
    two, two_s = _run(_torchrun(exp, root / "two"), root, root / "cache2")
    print(f"\nwall time: 1 x B {one_s:.1f} s, torchrun 2 x B/2 {two_s:.1f} s")
    return {"root": root, "datasets": tiny_datasets, "one": root / "one", "two": root / "two", "two_out": two}


def test_two_processes_log_the_one_process_curve(curves) -> None:
    one, two = _losses(curves["one"]), _losses(curves["two"])
    assert [s for s, _ in one] == [s for s, _ in two] == list(range(1, STEPS + 1))
    gaps = [abs(a - b) for (_, a), (_, b) in zip(one, two, strict=True)]
    print(f"\nmax |loss difference| over {STEPS} steps: {max(gaps):.3g}")
    assert max(gaps) <= LOSS_TOLERANCE, list(zip(one, two, strict=True))
    a = load_file(str(latest_checkpoint(curves["one"]) / "model.safetensors"))
    b = load_file(str(latest_checkpoint(curves["two"]) / "model.safetensors"))
    worst = max(float((a[k] - b[k]).abs().max()) for k in a)
    assert worst <= 1e-4, f"final weights differ by {worst}"
    # every rank prints its result, and reports the global batch's final loss (the logged mean)
    finals = [line for line in curves["two_out"].stdout.splitlines() if line.startswith("finished")]
    assert len(finals) == 2 and finals[0] == finals[1], finals


def test_vid2robot_s_contrastive_losses_pair_the_global_batch(curves) -> None:
    """VVCL and VTCL over 2 x B/2 are those over 1 x B (each process pairs its rows with every row)."""
    root = curves["root"]
    exp = write_experiment(
        root / "v2r.yaml", curves["datasets"], steps=STEPS, checkpoint_every=1000, scheduler="constant"
    )
    raw = yaml.safe_load(exp.read_text())
    raw["method"] = {"type": "vid2robot", **Vid2RobotConfig.tiny_overrides, "vvcl": True}
    exp.write_text(yaml.safe_dump(raw, sort_keys=False))
    _run([sys.executable, *_train_argv(exp, root / "v2r_one")], root, root / "cache4")
    _run(_torchrun(exp, root / "v2r_two"), root, root / "cache5")
    lines = {
        n: [json.loads(x) for x in (root / n / "metrics.jsonl").read_text().splitlines()]
        for n in ("v2r_one", "v2r_two")
    }
    for term in ("loss", "loss/vvcl", "loss/vtcl"):
        one, two = ([line[term] for line in lines[n]] for n in ("v2r_one", "v2r_two"))
        assert len(one) == len(two) == STEPS
        gaps = [abs(a - b) for a, b in zip(one, two, strict=True)]
        print(f"\n{term}: max |1 x B - 2 x B/2| over {STEPS} steps {max(gaps):.3g}")
        assert max(gaps) <= LOSS_TOLERANCE * max(1.0, abs(one[0])), (term, one, two)


def test_only_rank0_writes_the_run_directory(curves) -> None:
    _only_rank0_wrote(curves["two"], [3, 6])
    assert read_status(curves["two"])["state"] == "finished"
    assert not [p for p in curves["two"].iterdir() if p.name.startswith(".")], "temporary files left"


def test_the_checkpoint_holds_each_rank_s_own_rng_state(curves) -> None:
    state = torch.load(latest_checkpoint(curves["two"]) / "training_state.pt", weights_only=False)
    rank0, rank1 = state["rng_per_process"]
    assert torch.equal(rank0["torch"], state["rng"]["torch"])  # `rng` stays rank 0's
    assert not torch.equal(rank0["torch"], rank1["torch"])  # the ranks' dropout masks come from two streams
    assert rank0["python"] != rank1["python"]
    one = torch.load(latest_checkpoint(curves["one"]) / "training_state.pt", weights_only=False)
    assert "rng_per_process" not in one


def test_sigterm_to_the_launcher_and_resume_with_demo_features_cached_once(curves) -> None:
    """accelerate launch, SIGTERM to it mid-run: both ranks stop at the same step, rank 0 checkpoints it;
    torchrun --resume finishes the run. A method with a cached demo encoder encodes each demo once."""
    root = curves["root"]
    exp = write_experiment(root / "demo.yaml", curves["datasets"], steps=DEMO_STEPS, checkpoint_every=1000)
    raw = yaml.safe_load(exp.read_text())
    raw["method"] = {"type": "vid2robot", **Vid2RobotConfig.tiny_overrides}
    exp.write_text(yaml.safe_dump(raw, sort_keys=False))
    out, cache = root / "demo_run", root / "cache3"
    proc = subprocess.Popen(
        _accelerate(exp, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(cache)
    )
    try:
        _wait_for_step(out / "metrics.jsonl", 2, proc)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=1200)
    finally:
        proc.kill()
    assert proc.returncode != 0, "the launcher reported success after SIGTERM"
    for kind in ("demo(s) once", "robot video(s) once"):  # Vid2Robot caches both; rank 0 encodes each once
        logged = stderr.count(kind)
        assert logged == 1, f"{kind!r} logged {logged} times (once expected)\n{stderr}"
    status = read_status(out)
    stopped = status["step"]
    assert status["state"] == "interrupted" and status["message"] == "SIGTERM" and 2 <= stopped < DEMO_STEPS
    _only_rank0_wrote(out, [stopped])

    resumed, _ = _run(_torchrun(exp, out, "--resume"), root, cache)
    assert ENCODED not in resumed.stderr, "the resumed ranks encoded demos again instead of reading the cache"
    assert read_status(out)["state"] == "finished"
    _only_rank0_wrote(out, [stopped, DEMO_STEPS])
    assert torch.isfinite(torch.tensor([loss for _, loss in _losses(out)])).all()


def _wait_for_step(metrics: Path, step: int, proc: subprocess.Popen, timeout: float = 1500.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            tail = proc.stderr.read()[-4000:]
            raise AssertionError(f"training exited early with {proc.returncode}: {tail}")
        if metrics.is_file() and any(json.loads(x)["step"] >= step for x in metrics.read_text().splitlines()):
            return
        time.sleep(0.05)
    raise AssertionError(f"step {step} not reached in {timeout} s")
