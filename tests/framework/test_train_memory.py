"""A longer training run's memory stays flat: RSS after warm-up vs at the end (tiny policy, CPU)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from framework.config.loader import load_experiment
from framework.policy import Policy
from framework.training.loop import train
from tests.helpers import write_experiment


def rss_mb() -> float:
    """Resident set size of this process, MiB (from /proc/self/status)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def _rss_over_run(tmp_path: Path, datasets, monkeypatch, steps: int, checkpoint_every: int) -> list[float]:
    """RSS at each forward pass of a ``steps``-step run."""
    exp = write_experiment(
        tmp_path / "exp.yaml", datasets, steps=steps, checkpoint_every=checkpoint_every, log_every=10
    )
    (run,) = load_experiment(exp)
    samples: list[float] = []
    forward = Policy.forward

    def measured(self, batch, generator=None, **kwargs):
        samples.append(rss_mb())
        return forward(self, batch, generator=generator, **kwargs)

    monkeypatch.setattr(Policy, "forward", measured)
    start = time.perf_counter()
    result = train(run, tmp_path / "run", progress=False)
    print(f"{steps} steps in {time.perf_counter() - start:.1f} s")
    assert result.step == steps and len(samples) == steps
    return samples


def _check_flat(samples: list[float], warmup: int, limit_mb: float) -> None:
    after_warmup, end = max(samples[warmup - 5 : warmup]), samples[-1]
    print(f"RSS after {warmup} warm-up steps {after_warmup:.1f} MiB, at step {len(samples)} {end:.1f} MiB")
    assert end - after_warmup < limit_mb, f"RSS grew {end - after_warmup:.1f} MiB after warm-up"


def test_training_memory_flat_short(tmp_path, tiny_datasets, monkeypatch) -> None:
    samples = _rss_over_run(tmp_path, tiny_datasets, monkeypatch, steps=24, checkpoint_every=8)
    _check_flat(samples, warmup=10, limit_mb=30)


@pytest.mark.slow
def test_training_memory_flat_200_steps(tmp_path, tiny_datasets, monkeypatch) -> None:
    samples = _rss_over_run(tmp_path, tiny_datasets, monkeypatch, steps=200, checkpoint_every=50)
    _check_flat(samples, warmup=30, limit_mb=30)
