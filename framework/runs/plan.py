"""What ``dcvla run`` does for each run of an experiment file: its directory, commands and state.

A grid file expands into runs (:func:`framework.config.loader.load_experiment`); each becomes a
:class:`RunJob`: train it (``dcvla train FILE --run NAME --resume``: a finished run returns at once, an
interrupted one continues from its last checkpoint), then evaluate it (``dcvla eval RUN_DIR``). A job's
output goes to ``RUN_DIR/run.log``.
"""

from __future__ import annotations

import json
import shlex
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from framework.config.loader import Run, load_experiment
from framework.core.errors import InvalidInputError
from framework.rundir.layout import LOG_FILE, STATUS_FILE

SUMMARY_FILE = "eval/summary.json"  # written by `dcvla eval` when an evaluation is complete
EVAL_KEYS = ("demos", "episodes", "executed_steps", "max_steps", "seed")  # eval settings a summary records


@dataclass(frozen=True)
class RunJob:
    """One run of a grid: where it lives and the commands that train and evaluate it."""

    name: str  # run name (the file's name plus the grid point)
    run_dir: Path  # OUTPUT_DIR/NAME
    train_argv: tuple[str, ...]  # `dcvla train ...` arguments (without the program name)
    eval_argv: tuple[str, ...]  # `dcvla eval ...` arguments
    eval_settings: tuple[
        tuple[str, Any], ...
    ] = ()  # the file's eval settings a finished evaluation must have

    @property
    def log_path(self) -> Path:
        """The job's log file."""
        return self.run_dir / LOG_FILE

    def commands(self) -> list[str]:
        """The two shell commands of the job."""
        return [shlex.join(["dcvla", *self.train_argv]), shlex.join(["dcvla", *self.eval_argv])]


def plan_runs(file: str | Path, overrides: Sequence[str] = ()) -> tuple[list[Run], list[RunJob]]:
    """Expand an experiment file into its runs and their jobs.

    Args:
        file: The experiment file.
        overrides: ``--set`` values, applied to every run (and repeated in its train command).

    Returns:
        The runs and one job per run, in grid order.
    """
    runs = load_experiment(file, overrides)
    sets = [arg for value in overrides for arg in ("--set", value)]
    jobs = []
    for run in runs:
        run_dir = Path(run.config.output_dir) / run.name
        train_argv = ("train", str(file), *sets, "--out", str(run_dir), "--resume", "--no-progress")
        if len(runs) > 1 or run.point:
            train_argv = (*train_argv, "--run", run.name)
        evaluation = run.config.eval
        expected = {k: getattr(evaluation, k) for k in EVAL_KEYS}
        if evaluation.tasks is not None:
            expected["tasks"] = list(evaluation.tasks)
        eval_argv = ("eval", str(run_dir), "--no-progress")
        jobs.append(RunJob(run.name, run_dir, train_argv, eval_argv, tuple(expected.items())))
    return runs, jobs


def random_frozen(runs: Sequence[Run]) -> dict[str, list[str]]:
    """Per run name, the full-size frozen encoders built without weights (runs without any are left out).

    Runs of a file with ``allow_random_frozen: true`` are left out too.
    """
    out = {}
    for run in runs:
        listed = run.config.method.random_frozen_encoders()
        if listed and not run.config.allow_random_frozen:
            out[run.name] = listed
    return out


def check_frozen_weights(file: str | Path, runs: Sequence[Run]) -> None:
    """Refuse runs whose full-size frozen encoders have no weights (see :func:`random_frozen`).

    Raises:
        InvalidInputError: Naming the file, each such run and the ``method.*`` field to set.
    """
    missing = random_frozen(runs)
    if missing:
        lines = "\n  ".join(f"{name}: method.{', method.'.join(fields)}" for name, fields in missing.items())
        raise InvalidInputError(
            f"{file}: {len(missing)} run(s) would train with a randomly initialised frozen encoder (its "
            f"features never learn); set the weights field(s):\n  {lines}\n"
            "or `allow_random_frozen: true` in the file to run them anyway"
        )


def job_state(job: RunJob) -> str:
    """``done``, ``trained``, ``started`` (has a status, unfinished) or ``new``.

    ``done``: trained, and evaluated completely with the file's current evaluation settings (an evaluation
    with other settings leaves the run ``trained``; ``dcvla eval`` then says how to replace it).
    """
    status_path = job.run_dir / STATUS_FILE
    if not status_path.is_file():
        return "new"
    status = json.loads(status_path.read_text())
    if status.get("state") != "finished":
        return "started"
    summary_path = job.run_dir / SUMMARY_FILE
    if not summary_path.is_file():
        return "trained"
    summary = json.loads(summary_path.read_text())
    recorded = summary.get("settings", {})
    if summary.get("complete") and all(recorded.get(k) == v for k, v in job.eval_settings):
        return "done"
    return "trained"


def python_argv(argv: Sequence[str]) -> list[str]:
    """A subprocess command running ``dcvla ARGV`` with this interpreter (no reliance on ``PATH``)."""
    return [sys.executable, "-m", "framework.cli", *argv]
