"""``dcvla analyze learning``: success vs training step from checkpoint evaluations, with Wilson intervals."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from results_helpers import write_summary

from framework.cli import main
from framework.core.errors import InvalidInputError
from framework.results.learning_curve import curve_points


def _checkpoint_eval(run: Path, step: int, tasks: dict, splits: dict) -> None:
    """``run/eval_checkpoints/step_XXXXXXXX/summary.json`` (where ``dcvla eval --checkpoint`` writes it)."""
    written = write_summary(run / "scratch", tasks, splits=splits, checkpoint_step=step)
    folder = run / "eval_checkpoints" / f"step_{step:08d}"
    folder.mkdir(parents=True)
    written.rename(folder / "summary.json")


def _run(tmp_path: Path) -> Path:
    run = tmp_path / "method=no_demo"
    splits = {"press_button": "seen", "pick_cup": "unseen"}
    _checkpoint_eval(run, 1000, {"press_button": (2, 20), "pick_cup": (0, 5)}, splits)
    _checkpoint_eval(run, 2000, {"press_button": (9, 20)}, splits)
    write_summary(run, {"press_button": (17, 20), "pick_cup": (1, 5)}, splits=splits, checkpoint_step=3000)
    return run


def test_points_per_checkpoint_split_and_task(tmp_path: Path) -> None:
    points = curve_points([_run(tmp_path)])
    pooled = [(p.step, p.split, p.successes, p.episodes) for p in points if p.task is None]
    assert pooled == [
        (1000, "seen", 2, 20),
        (1000, "unseen", 0, 5),
        (2000, "seen", 9, 20),
        (3000, "seen", 17, 20),
        (3000, "unseen", 1, 5),
    ]
    last = next(p for p in points if p.step == 3000 and p.task is None and p.split == "seen")
    assert last.to_json()["ci"] == [63.96, 94.76]  # Wilson 95% of 17/20, worked by hand: (0.6396, 0.9476)


def test_cli_prints_points_and_writes_the_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = _run(tmp_path)
    out = tmp_path / "curve.png"
    assert main(["analyze", "learning", str(run), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "3000 seen   (all)" in printed and "85.0% [64.0, 94.8] n=20" in printed
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["analyze", "learning", str(run), "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)) == 10


def test_a_run_without_evaluations_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "run").mkdir()
    with pytest.raises(InvalidInputError, match="no evaluation"):
        curve_points([tmp_path / "run"])
