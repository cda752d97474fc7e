"""Pretraining run directories: SIGTERM writes a checkpoint of the last step and resume continues it."""

from __future__ import annotations

import os
import signal

import pytest
import torch
from torch import nn

from framework.core.errors import InvalidInputError, TrainingInterrupted
from framework.rundir.checkpoint import latest_checkpoint
from framework.training.pretrain import PretrainRun


def _run(out, resume: bool = False) -> tuple[PretrainRun, nn.Linear]:
    torch.manual_seed(0)
    model = nn.Linear(2, 1)
    optimizer = torch.optim.SGD(model.parameters(), lr=0.1)
    return PretrainRun(out, {"lr": 0.1}, {"m": model}, optimizer, [], 10, resume=resume), model


def _steps(run: PretrainRun, model: nn.Linear, signal_after: int | None):
    def train(on_step):
        for step in range(run.start_step + 1, 5):
            loss = model(torch.ones(1, 2)).pow(2).sum()
            run.optimizer.zero_grad()
            loss.backward()
            run.optimizer.step()
            if step == signal_after:
                os.kill(os.getpid(), signal.SIGTERM)
            on_step(step, {"loss/x": float(loss.detach())})

    return train


def test_sigterm_checkpoints_the_last_step_and_resume_finishes(tmp_path) -> None:
    out = tmp_path / "run"
    run, model = _run(out)
    with pytest.raises(TrainingInterrupted) as info:
        run.run(_steps(run, model, signal_after=2), 4)
    assert info.value.step == 2 and info.value.exit_code == 128 + signal.SIGTERM
    assert latest_checkpoint(out).name == "step_00000002"
    with pytest.raises(InvalidInputError, match="--resume"):
        _run(out)
    resumed, model = _run(out, resume=True)
    assert resumed.start_step == 2
    resumed.run(_steps(resumed, model, signal_after=None), 4)
    assert latest_checkpoint(out).name == "step_00000004"
    steps = [line.split(",")[0] for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert len(steps) == 4
