"""The runs behind a table: an experiment file's grid, or the run directories found under a folder.

* **Experiment file.** :func:`framework.config.loader.load_experiment` gives the runs in grid order; a
  run's directory is ``<output_dir>/<run name>``; the table block is the first run's ``table:``.
* **Runs directory.** Every folder below it holding ``config.yaml`` and ``run.json`` is a run. Its labels
  are the last segment of ``run.json``'s ``name`` (``axis=label,axis=label``); the table block is the
  first run's (in path order) ``table:``. There is no grid order to follow, so the tables put the axis
  labels listed in the table block's ``labels`` first, in that order, and the others after, in path order.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from framework.config.schema import TableConfig
from framework.core.errors import InvalidInputError
from framework.results.summary import EvalSummary, load_eval_summary
from framework.rundir.layout import CONFIG_FILE, RUN_FILES


@dataclass(frozen=True)
class RunResult:
    """One run and its evaluation (if any)."""

    name: str  # run name (``<experiment>/axis=label,...`` for a grid point)
    labels: dict[str, str]  # grid point as {axis: label} (empty without a grid)
    run_dir: Path  # the run directory
    summary: EvalSummary | None  # its evaluation (None: not evaluated yet)
    demos: str | None = None  # the conditioning demos its config asks for (eval.demos; None: unknown)


@dataclass(frozen=True)
class ResultSet:
    """The runs of one table, in order, and how to arrange them."""

    source: str  # the experiment file or runs directory given (names the errors)
    runs: tuple[RunResult, ...]  # grid order (experiment file) or path order (runs directory)
    table: TableConfig | None  # the table block (None: a flat one-row-per-run list)
    root: Path  # the folder the runs share (plots go here unless --out says otherwise)
    grid_order: bool  # runs are in grid order (experiment file), else in path order (runs directory)


def collect_results(path: str | Path) -> ResultSet:
    """The runs of an experiment file, or of the run directories under a folder, with their evaluations.

    Args:
        path: An experiment file (YAML) or a directory of run directories (searched recursively).

    Raises:
        InvalidInputError: Path missing, a folder without run directories, an unreadable ``run.json``, or an
            invalid experiment file / summary (errors name the file and key).
    """
    path = Path(path)
    if path.is_dir():
        return _from_runs_dir(path)
    if not path.exists():
        raise InvalidInputError(
            f"{path}: no such file or directory (expected an experiment file or a runs dir)"
        )
    return _from_experiment(path)


def _from_experiment(path: Path) -> ResultSet:
    from framework.config.loader import load_experiment

    runs = load_experiment(path)
    results = []
    for run in runs:
        run_dir = Path(run.config.output_dir) / run.name
        demos = run.config.eval.demos
        results.append(RunResult(run.name, run.labels, run_dir, load_eval_summary(run_dir), demos))
    first = runs[0]
    root = Path(first.config.output_dir) / first.config.name
    return ResultSet(
        source=str(path), runs=tuple(results), table=first.config.table, root=root, grid_order=True
    )


def find_run_dirs(root: Path) -> list[Path]:
    """Folders under ``root`` (itself included) holding ``config.yaml`` and ``run.json``, in path order."""
    found = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        if all(name in filenames for name in RUN_FILES):
            found.append(Path(dirpath))
    return found


def _run_name(run_dir: Path) -> str:
    path = run_dir / "run.json"
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidInputError(f"{path}: cannot read the file: {exc}") from None
    except json.JSONDecodeError as exc:
        raise InvalidInputError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno})") from None
    name = info.get("name") if isinstance(info, dict) else None
    if not isinstance(name, str) or not name:
        raise InvalidInputError(f"{path}: name: expected the run name (a non-empty string), got {name!r}")
    return name


def labels_of(name: str) -> dict[str, str]:
    """``{axis: label}`` from a run name's last segment (``axis=label,axis=label``; none: ``{}``)."""
    last = name.rsplit("/", 1)[-1]
    parts = last.split(",")
    if not all("=" in part for part in parts):
        return {}
    return dict(part.split("=", 1) for part in parts)


def _from_runs_dir(root: Path) -> ResultSet:
    from framework.config.loader import load_experiment

    run_dirs = find_run_dirs(root)
    if not run_dirs:
        raise InvalidInputError(
            f"{root}: no run directories found (folders holding {' and '.join(RUN_FILES)})"
        )
    configs = [load_experiment(run_dir / CONFIG_FILE)[0].config for run_dir in run_dirs]
    runs = []
    for run_dir, config in zip(run_dirs, configs, strict=True):
        name = _run_name(run_dir)
        runs.append(RunResult(name, labels_of(name), run_dir, load_eval_summary(run_dir), config.eval.demos))
    table = configs[0].table
    return ResultSet(source=str(root), runs=tuple(runs), table=table, root=root, grid_order=False)
