"""Reading eval/summary.json: validation errors name the file and key; tir.py needs no robosuite."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from results_helpers import write_summary

from framework.core.errors import InvalidInputError
from framework.results.summary import load_eval_summary


def test_reads_counts(tmp_path: Path) -> None:
    write_summary(tmp_path, {"pick_cup": (1, 2), "push_can": (2, 2)}, complete=False)
    summary = load_eval_summary(tmp_path)
    assert summary is not None and not summary.complete
    assert (summary.successes, summary.episodes, summary.checkpoint_step) == (3, 4, 150)
    assert summary.tasks["pick_cup"].successes == 1 and list(summary.tasks) == ["pick_cup", "push_can"]
    assert load_eval_summary(tmp_path / "other") is None  # not evaluated


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.pop("tasks"), r"tasks: required key missing"),
        (lambda d: d.update(complete="yes"), r"complete: expected true or false, got 'yes'"),
        (lambda d: d["tasks"]["pick_cup"].update(successes=5), r"tasks.pick_cup.successes: 5 successes of 2"),
        (
            lambda d: d["tasks"]["pick_cup"].update(episodes=-1),
            r"tasks.pick_cup.episodes: expected a non-negative",
        ),
        (lambda d: d["tasks"]["pick_cup"].pop("episodes"), r"tasks.pick_cup.episodes: required key missing"),
        (lambda d: d.update(successes=0), r"tasks: the tasks add up to 1/2 .* successes=0, episodes=2"),
        (lambda d: d.update(tasks=[1]), r"tasks: expected a mapping"),
    ],
)
def test_bad_summaries(tmp_path: Path, edit, message: str) -> None:
    path = write_summary(tmp_path, {"pick_cup": (1, 2)})
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))
    with pytest.raises(InvalidInputError, match=message) as info:
        load_eval_summary(tmp_path)
    assert str(info.value).startswith(f"{path}: ")


def test_tir_loads_without_robosuite() -> None:
    code = (
        "import sys; sys.modules['robosuite'] = None; sys.modules['mujoco'] = None\n"
        "from framework.results.cli import benchmark_tir\n"
        "tir = benchmark_tir(); assert tir and all(0 < v < 100 for v in tir.values()), tir\n"
        "assert 'robosuite' not in {m for m, v in sys.modules.items() if v is not None}\n"
    )
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
