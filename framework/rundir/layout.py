"""The run-directory contract: which files a run directory holds and how they are written and read.

A training run directory holds::

    config.yaml      the resolved experiment config (exactly dump_config: resumes compare its text)
    run.json         provenance: name, source, grid point, git commit, command, created, dcvla version
    normalizer.json  the state/action normalizer (also in every checkpoint's meta.json)
    status.json      running / finished / interrupted / failed, the step and a message (atomic)
    metrics.jsonl    one JSON line per logged step
    metrics.png      the metrics plot
    run.log          the output of `dcvla run`'s train + eval jobs
    checkpoints/     step_XXXXXXXX/ and `latest` (framework.rundir.checkpoint)
    tensorboard/     TensorBoard event files, with train.loggers: [tensorboard] (framework.rundir.trackers)
    wandb/           W&B run folders and train.id, with train.loggers: [wandb]

and, once evaluated, the evaluation records (framework.evaluation.records). Everything is written
atomically (a temporary file, then a rename), so an interrupted job never leaves half a file.
"""

from __future__ import annotations

import datetime as dt
import importlib.metadata
import json
import os
import shlex
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from framework.core.atomic import atomic_write_text
from framework.core.errors import DcvlaError, InvalidInputError, TrainingInterrupted

if TYPE_CHECKING:
    from framework.config.loader import Run

CONFIG_FILE = "config.yaml"  # the resolved config
RUN_INFO_FILE = "run.json"  # provenance
NORMALIZER_FILE = "normalizer.json"  # the state/action normalizer
STATUS_FILE = "status.json"  # the run's state
METRICS_FILE = "metrics.jsonl"  # one JSON object per logged step
LOG_FILE = "run.log"  # a `dcvla run` job's train + eval output
RUN_FILES = (CONFIG_FILE, RUN_INFO_FILE)  # the files that make a folder a run directory
# config sections that do not change the trained model (a run resumes or is skipped when only they differ)
NOT_TRAINING_KEYS = ("eval", "table", "description")
NOT_TRAINING_FIELDS = (("train", "loggers"),)  # (section, field) pairs that do not change it either


def write_status(run_dir: Path, state: str, step: int, message: str = "") -> None:
    """Record the run state (running / finished / interrupted / failed) in ``status.json`` atomically."""
    payload = {
        "state": state,
        "step": step,
        "message": message,
        "updated": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    atomic_write_text(Path(run_dir) / STATUS_FILE, json.dumps(payload, indent=2) + "\n")


def read_status(run_dir: Path) -> dict[str, Any] | None:
    """The run's ``status.json``, or None."""
    path = Path(run_dir) / STATUS_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def failure_message(exc: BaseException) -> str:
    """The ``status.json`` message of a failure: a DcvlaError's own text, else the type and the text.

    A DcvlaError's message already names the file and key (e.g. a DatasetError's ``path: message``).
    """
    return str(exc) if isinstance(exc, DcvlaError) else f"{type(exc).__name__}: {exc}"


@dataclass
class Attempt:
    """How far a training attempt got: what :func:`recording_failure` writes when it fails."""

    step: int = 0  # the last completed optimizer step
    writes_files: bool = True  # whether this process writes the run directory's files (the main process)


@contextmanager
def recording_failure(run_dir: Path, step: int = 0) -> Iterator[Attempt]:
    """Within the block, an exception leaves ``status.json`` at "failed" with its message, never "running".

    Covers everything a training attempt does after its run directory is prepared (building the data,
    the model, the loop): a :class:`~framework.core.errors.DatasetError` of a damaged file read while
    preparing data or mid-training, a non-finite loss, any other error. A
    :class:`~framework.core.errors.TrainingInterrupted` passes through untouched (the loop wrote
    "interrupted" with its checkpoint); a KeyboardInterrupt (a second Ctrl-C) writes "interrupted".
    The exception is re-raised.

    Args:
        run_dir: The run directory.
        step: The step the attempt starts from (a resumed run's checkpoint step).

    Yields:
        The attempt: the block keeps ``step`` current and sets ``writes_files`` once it knows whether
        this is the main process (until then, processes other than ``RANK`` 0 write nothing).
    """
    attempt = Attempt(step=step, writes_files=os.environ.get("RANK", "0") == "0")
    try:
        yield attempt
    except TrainingInterrupted:
        raise
    except KeyboardInterrupt:
        if attempt.writes_files:
            write_status(
                run_dir, "interrupted", attempt.step, "aborted (KeyboardInterrupt) without a checkpoint"
            )
        raise
    except Exception as exc:
        if attempt.writes_files:
            write_status(run_dir, "failed", attempt.step, failure_message(exc))
        raise


def mark_failed_if_running(run_dir: Path, message: str) -> bool:
    """Turn a ``status.json`` left at "running" (its process died unrecorded, e.g. killed) into "failed".

    Args:
        run_dir: The run directory.
        message: Why, for the status (e.g. the exit code and the log to read).

    Returns:
        Whether the status was rewritten.
    """
    status = read_status(run_dir)
    if not status or status.get("state") != "running":
        return False
    write_status(run_dir, "failed", int(status.get("step", 0)), message)
    return True


def trim_metrics(run_dir: Path, last_step: int) -> None:
    """Drop metrics lines logged after ``last_step`` (the steps a resumed run will redo)."""
    path = run_dir / METRICS_FILE
    if not path.is_file():
        return
    kept = [line for line in path.read_text().splitlines() if line and json.loads(line)["step"] <= last_step]
    atomic_write_text(path, "".join(line + "\n" for line in kept))


def same_training_config(run: Run, run_dir: Path) -> bool:
    """Whether ``run_dir`` was trained with ``run``'s config (eval, table, logger settings may differ)."""
    import yaml

    from framework.config.loader import dump_config

    saved = Path(run_dir) / CONFIG_FILE
    if not saved.is_file():
        return True
    if saved.read_text() == dump_config(run.config):
        return True
    old, new = saved_config(saved), yaml.safe_load(dump_config(run.config))
    for key in NOT_TRAINING_KEYS:
        old.pop(key, None), new.pop(key, None)
    for section, field in NOT_TRAINING_FIELDS:
        for config in (old, new):
            if isinstance(config.get(section), dict):
                config[section].pop(field, None)
    return old == new


def saved_config(saved: Path) -> dict[str, Any]:
    """A run's ``config.yaml`` as the current schema resolves it (an older file's keys read as today's)."""
    import yaml

    from framework.config.loader import dump_config, load_experiment

    try:
        (old,) = load_experiment(saved)
    except (DcvlaError, ValueError):  # not valid any more: compared as written (and so found different)
        return yaml.safe_load(saved.read_text())
    return yaml.safe_load(dump_config(old.config))


def refresh_config(run: Run, run_dir: Path) -> None:
    """Rewrite ``config.yaml`` when only eval/table/logger settings changed (``dcvla eval`` reads them)."""
    from framework.config.loader import dump_config

    text = dump_config(run.config)
    if (Path(run_dir) / CONFIG_FILE).read_text() != text:
        atomic_write_text(Path(run_dir) / CONFIG_FILE, text)


def prepare_run_dir(run: Run, run_dir: Path, resume: bool, command: str, writes: bool = True) -> Path | None:
    """Create or check a training run directory; return the checkpoint to resume from, if any.

    Args:
        run: The run.
        run_dir: Its directory.
        resume: Continue from the latest checkpoint there.
        command: The command stored in ``run.json``.
        writes: Create the directory and write (or refresh) ``config.yaml`` / ``run.json``; False on the
            processes of a multi-process launch other than rank 0, which only check.

    Raises:
        InvalidInputError: Checkpoints there without ``resume``, or of another config.
    """
    from framework.rundir.checkpoint import latest_checkpoint

    existing = latest_checkpoint(run_dir) if run_dir.exists() else None
    if existing is not None and not resume:
        raise InvalidInputError(
            f"{run_dir}: this run directory already has checkpoints of an unfinished or different run; "
            "pass --resume to continue it or --out to start a new run elsewhere"
        )
    if existing is not None:
        if not same_training_config(run, run_dir):
            raise InvalidInputError(
                f"{run_dir / CONFIG_FILE}: the resolved config differs from the one this run was started "
                "with; resume with the same file and --set values, or start a new run with --out"
            )
        if writes:
            refresh_config(run, run_dir)
        return existing
    if writes:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_run_files(run_dir, run, command)
    return None


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        done = subprocess.run(
            ["git", *args], cwd=cwd, capture_output=True, text=True, timeout=30, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def _git_state(source: str) -> tuple[str | None, bool | None]:
    """HEAD commit and dirtiness (tracked files only) of the repository holding ``source`` (or the cwd)."""
    folder = Path(source).parent
    cwd = folder if folder.is_dir() else Path.cwd()
    commit = _git(["rev-parse", "HEAD"], cwd)
    if commit is None:
        return None, None
    status = _git(["status", "--porcelain", "--untracked-files=no"], cwd)
    return commit, None if status is None else bool(status)


def _version() -> str | None:
    try:
        return importlib.metadata.version("dcvla")
    except importlib.metadata.PackageNotFoundError:
        return None


def write_run_files(run_dir: str | Path, run: Run, command: str) -> None:
    """Write ``config.yaml`` (the resolved config) and ``run.json`` (provenance) into ``run_dir``, atomically.

    ``config.yaml`` is exactly :func:`dump_config` of the run's config (no header), so a resumed run can
    compare texts.

    ``run.json`` holds ``name``, ``source``, ``grid_point``, ``git_commit`` and ``git_dirty`` (of the
    repository holding the experiment file, else of the current directory; null outside git; dirty counts
    tracked files only), ``command`` (reruns the run), ``created`` (UTC, ISO 8601) and ``dcvla_version``.

    Args:
        run_dir: The run directory (created if missing).
        run: The run.
        command: One-line shell command that reruns it (usually :func:`rerun_command`).
    """
    from framework.config.loader import dump_config

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / CONFIG_FILE, dump_config(run.config))
    commit, dirty = _git_state(run.source)
    info = {
        "name": run.name,
        "source": run.source,
        "grid_point": run.point,
        "git_commit": commit,
        "git_dirty": dirty,
        "command": " ".join(command.splitlines()),
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "dcvla_version": _version(),
    }
    atomic_write_text(run_dir / RUN_INFO_FILE, json.dumps(info, indent=2, default=str) + "\n")


def rerun_command(run_dir: str | Path) -> str:
    """The shell command rerunning a run from its directory: ``dcvla train <dir>/config.yaml --out <dir>``."""
    run_dir = Path(run_dir)
    return shlex.join(["dcvla", "train", str(run_dir / CONFIG_FILE), "--out", str(run_dir)])
