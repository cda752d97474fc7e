"""An evaluation's files under ``RUN_DIR/eval``: settings, per-episode records, summary.

``episodes.jsonl`` gets one JSON line per finished episode, each written whole and fsynced, so a killed
evaluation loses at most the line being written; :func:`read_records` drops (and truncates away) such a
half line, and a rerun continues with the episodes that have no record. ``settings.json`` holds what the
records depend on; ``summary.json`` (written atomically) is the contract with the results tables::

    {"run_dir", "checkpoint_step", "demos", "complete", "settings", "episodes", "successes",
     "tasks": {task: {"split", "episodes", "successes", "success_rate", "failures": {kind: count}}},
     "splits": {"seen" | "unseen": {"tasks", "episodes", "successes", "success_rate"}}}

A task's split is ``"seen"`` (held-out seeds of a task the policy trained on) or ``"unseen"``; records keep
it (``"split"``; records written before it existed read as unseen).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from framework.core.atomic import atomic_write_text
from framework.core.errors import InvalidInputError

log = logging.getLogger(__name__)

EVAL_DIR = "eval"
SWAPPED_SUFFIX = "_swapped_demos"  # RUN_DIR/eval_swapped_demos: the same episodes with other episodes' demos
CHECKPOINT_EVALS = "eval_checkpoints"  # RUN_DIR/eval_checkpoints/step_XXXXXXXX: evaluations of one checkpoint
EPISODES = "episodes.jsonl"
SETTINGS = "settings.json"
SUMMARY = "summary.json"
VIDEOS = "videos"
RECORD_KEYS = ("task", "seed", "seed_index", "demos", "success", "steps", "wall_s", "failure")


def eval_dir_of(run_dir: Path, checkpoint: int | None = None, swapped_demos: bool = False) -> Path:
    """Where an evaluation of ``run_dir`` lives: ``eval/`` (latest checkpoint) or its checkpoint's folder.

    With ``swapped_demos`` the folder's name ends in ``_swapped_demos`` (the tables never read it).
    """
    suffix = SWAPPED_SUFFIX if swapped_demos else ""
    if checkpoint is None:
        return Path(run_dir) / f"{EVAL_DIR}{suffix}"
    return Path(run_dir) / CHECKPOINT_EVALS / f"step_{int(checkpoint):08d}{suffix}"


def read_records(path: Path) -> list[dict[str, Any]]:
    """The records of ``episodes.jsonl`` (none if missing); a half-written last line is truncated away.

    Raises:
        InvalidInputError: A malformed complete line (not a kill's half line).
    """
    if not path.is_file():
        return []
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end < len(data):
        log.warning(
            "%s: dropping a half-written last line (%d bytes) from an interrupted run", path, len(data) - end
        )
        with open(path, "r+b") as handle:
            handle.truncate(end)
            handle.flush()
            os.fsync(handle.fileno())
    records = []
    for number, line in enumerate(data[:end].decode("utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as exc:
            raise InvalidInputError(f"{path}: line {number} is not JSON ({exc}); fix or delete it") from exc
        missing = [k for k in RECORD_KEYS if not isinstance(record, dict) or k not in record]
        if missing:
            raise InvalidInputError(f"{path}: line {number} lacks {missing} (expected {list(RECORD_KEYS)})")
        records.append(record)
    return records


class RecordWriter:
    """Appends records to ``episodes.jsonl``, one whole line at a time, flushed and fsynced."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._handle = open(path, "a", encoding="utf-8")  # noqa: SIM115 (closed by close())

    def write(self, record: Mapping[str, Any]) -> None:
        """Append one record."""
        self._handle.write(json.dumps(dict(record)) + "\n")
        self._handle.flush()
        os.fsync(self._handle.fileno())

    def close(self) -> None:
        """Close the file."""
        self._handle.close()


def check_settings(eval_dir: Path, settings: Mapping[str, Any], overwrite: bool) -> None:
    """Start, resume or refuse: ``settings.json`` must match ``settings`` unless ``overwrite``.

    With ``overwrite`` (or a first run) the previous records, summary and videos are removed and the new
    settings written.

    Raises:
        InvalidInputError: Recorded episodes under other settings, without ``overwrite``.
    """
    path = eval_dir / SETTINGS
    episodes = eval_dir / EPISODES
    previous = None
    if path.is_file():
        try:
            previous = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InvalidInputError(
                f"{path}: unreadable ({exc}); rerun with --overwrite to start over"
            ) from exc
    if previous == dict(settings) and not overwrite:
        return
    if not overwrite and (previous is not None or episodes.is_file()):
        previous = previous or {}
        changed = sorted(k for k in {*settings, *previous} if previous.get(k) != settings.get(k))
        diff = ", ".join(f"{k}: {previous.get(k)!r} -> {settings.get(k)!r}" for k in changed)
        raise InvalidInputError(
            f"{path}: {eval_dir} holds an evaluation with other settings ({diff or 'no settings file'}); "
            "rerun with the same settings to resume it, or with --overwrite to discard it and start over"
        )
    for name in (EPISODES, SUMMARY):
        (eval_dir / name).unlink(missing_ok=True)
    shutil.rmtree(eval_dir / VIDEOS, ignore_errors=True)
    atomic_write_text(path, json.dumps(dict(settings), indent=2) + "\n")


def failure_kind(failure: str | None) -> str | None:
    """The summary's failure key: ``"timeout"``, or ``"error: <Type>"`` of ``"error: <Type>: <message>"``."""
    if failure is None:
        return None
    parts = failure.split(": ", 2)
    return ": ".join(parts[:2]) if parts[0] == "error" else failure


def summarize(
    run_dir: Path,
    settings: Mapping[str, Any],
    tasks: Sequence[str],
    records: Iterable[Mapping[str, Any]],
    complete: bool,
    splits: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """The summary of ``records`` (see the module docstring); every task of ``tasks`` has an entry.

    Args:
        run_dir: The run directory.
        settings: The evaluation's settings (``settings.json``).
        tasks: The evaluated tasks.
        records: The episode records.
        complete: Whether every selected episode has a record.
        splits: ``{task: "seen" | "unseen"}`` (None, or a task missing: the records' own ``split``, else
            unseen).
    """
    splits = dict(splits or {})

    def empty(task: str) -> dict[str, Any]:
        return {
            "split": splits.get(task, "unseen"),
            "episodes": 0,
            "successes": 0,
            "success_rate": None,
            "failures": {},
        }

    per_task: dict[str, dict[str, Any]] = {t: empty(t) for t in tasks}
    for record in records:
        entry = per_task.setdefault(record["task"], empty(record["task"]))
        if record["task"] not in splits and record.get("split") in ("seen", "unseen"):
            entry["split"] = record["split"]
        entry["episodes"] += 1
        entry["successes"] += int(bool(record["success"]))
        kind = failure_kind(record["failure"])
        if kind is not None:
            entry["failures"][kind] = entry["failures"].get(kind, 0) + 1
    by_split: dict[str, dict[str, Any]] = {}
    for task, entry in per_task.items():
        if entry["episodes"]:
            entry["success_rate"] = entry["successes"] / entry["episodes"]
        pooled = by_split.setdefault(entry["split"], {"tasks": [], "episodes": 0, "successes": 0})
        pooled["tasks"].append(task)
        pooled["episodes"] += entry["episodes"]
        pooled["successes"] += entry["successes"]
    for pooled in by_split.values():
        pooled["success_rate"] = pooled["successes"] / pooled["episodes"] if pooled["episodes"] else None
    return {
        "run_dir": str(run_dir),
        "checkpoint_step": settings["checkpoint_step"],
        "demos": settings["demos"],
        "complete": complete,
        "settings": dict(settings),
        "episodes": sum(e["episodes"] for e in per_task.values()),
        "successes": sum(e["successes"] for e in per_task.values()),
        "tasks": per_task,
        "splits": dict(sorted(by_split.items(), key=lambda item: item[0] != "seen")),
    }


def write_summary(eval_dir: Path, summary: Mapping[str, Any]) -> Path:
    """Write ``summary.json`` atomically; returns its path."""
    path = eval_dir / SUMMARY
    atomic_write_text(path, json.dumps(dict(summary), indent=2) + "\n")
    return path
