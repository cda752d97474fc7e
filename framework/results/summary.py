"""Reading a run's evaluation summary (``<run_dir>/eval/summary.json``, written by ``dcvla eval``).

Read: ``complete`` (false: a partial evaluation), ``episodes``, ``successes``, ``tasks`` (``{task:
{episodes, successes, split, ...}}``; a task without ``split`` is unseen, as every evaluated task was before
seen tasks had evaluation seeds), and, to check that a table cell holds what it claims, ``demos`` and
``settings``. Other keys (``failures``, ...) are ignored, so the evaluation module may add fields without
breaking the tables.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from framework.core.errors import InvalidInputError

SUMMARY_FILE = Path("eval") / "summary.json"  # where a run directory keeps its evaluation summary


@dataclass(frozen=True)
class TaskCounts:
    """Episodes and successes of one task in one evaluation."""

    episodes: int  # evaluated episodes of the task
    successes: int  # successful ones among them
    split: str = "unseen"  # "seen": held-out seeds of a training task; "unseen": a task never trained on


@dataclass(frozen=True)
class EvalSummary:
    """The counts of one run's evaluation."""

    path: Path  # the summary file read
    complete: bool  # False: the evaluation stopped before every episode ran (a partial result)
    episodes: int  # evaluated episodes, all tasks
    successes: int  # successful episodes, all tasks
    tasks: dict[str, TaskCounts]  # per-task counts, in the file's order
    checkpoint_step: int | None  # training step of the evaluated checkpoint (None: not recorded)
    demos: str | None = None  # the conditioning demos of the evaluation ("cross" | "same"; None: unknown)
    settings: dict[str, Any] = field(default_factory=dict)  # the evaluation's settings.json (may be empty)

    def split_counts(self, split: str) -> TaskCounts | None:
        """Episodes and successes pooled over the tasks of ``split`` (None: no task of that split)."""
        counts = [c for c in self.tasks.values() if c.split == split]
        if not counts:
            return None
        return TaskCounts(sum(c.episodes for c in counts), sum(c.successes for c in counts), split)

    @property
    def splits(self) -> tuple[str, ...]:
        """The splits of the evaluated tasks, seen first."""
        return tuple(sorted({c.split for c in self.tasks.values()}, key=lambda s: s != "seen"))


def _count(value: Any, path: Path, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InvalidInputError(f"{path}: {key}: expected a non-negative integer, got {value!r}")
    return value


def _counts(entry: Any, path: Path, key: str) -> TaskCounts:
    if not isinstance(entry, dict):
        raise InvalidInputError(f"{path}: {key}: expected a mapping with episodes and successes")
    for name in ("episodes", "successes"):
        if name not in entry:
            raise InvalidInputError(f"{path}: {key}.{name}: required key missing")
    episodes = _count(entry["episodes"], path, f"{key}.episodes")
    successes = _count(entry["successes"], path, f"{key}.successes")
    if successes > episodes:
        raise InvalidInputError(
            f"{path}: {key}.successes: {successes} successes of {episodes} episodes (expected <= episodes)"
        )
    split = entry.get("split", "unseen")
    if split not in ("seen", "unseen"):
        raise InvalidInputError(f"{path}: {key}.split: expected seen or unseen, got {split!r}")
    return TaskCounts(episodes=episodes, successes=successes, split=split)


def parse_eval_summary(data: Any, path: Path) -> EvalSummary:
    """Validate the decoded JSON of a summary file.

    Args:
        data: The decoded JSON.
        path: The file it came from (names the errors).

    Raises:
        InvalidInputError: A missing key, a wrong type, more successes than episodes, or task counts that
            do not add up to the totals, naming the file and the key.
    """
    if not isinstance(data, dict):
        raise InvalidInputError(f"{path}: expected a JSON object, got {type(data).__name__}")
    for key in ("complete", "episodes", "successes", "tasks"):
        if key not in data:
            raise InvalidInputError(f"{path}: {key}: required key missing")
    if not isinstance(data["complete"], bool):
        raise InvalidInputError(f"{path}: complete: expected true or false, got {data['complete']!r}")
    total = _counts(data, path, "(top level)")
    raw_tasks = data["tasks"]
    if not isinstance(raw_tasks, dict):
        raise InvalidInputError(f"{path}: tasks: expected a mapping {{task: {{episodes, successes}}}}")
    tasks = {str(task): _counts(entry, path, f"tasks.{task}") for task, entry in raw_tasks.items()}
    episodes = sum(c.episodes for c in tasks.values())
    successes = sum(c.successes for c in tasks.values())
    if (episodes, successes) != (total.episodes, total.successes):
        raise InvalidInputError(
            f"{path}: tasks: the tasks add up to {successes}/{episodes} successes/episodes, but the totals "
            f"are successes={total.successes}, episodes={total.episodes}"
        )
    step = data.get("checkpoint_step")
    demos = data.get("demos")
    settings = data.get("settings")
    return EvalSummary(
        path=path,
        complete=data["complete"],
        episodes=total.episodes,
        successes=total.successes,
        tasks=tasks,
        checkpoint_step=step if isinstance(step, int) and not isinstance(step, bool) else None,
        demos=demos if isinstance(demos, str) else None,
        settings=dict(settings) if isinstance(settings, dict) else {},
    )


def load_eval_summary(run_dir: str | Path) -> EvalSummary | None:
    """The evaluation summary of a run directory.

    Args:
        run_dir: A run directory.

    Returns:
        The summary, or None when the run has no ``eval/summary.json`` (not evaluated yet).

    Raises:
        InvalidInputError: The file cannot be read, is not JSON, or does not validate.
    """
    path = Path(run_dir) / SUMMARY_FILE
    return load_summary_file(path) if path.is_file() else None


def load_summary_file(path: Path) -> EvalSummary:
    """A ``summary.json`` file (``eval/`` or a checkpoint's evaluation folder), validated.

    Raises:
        InvalidInputError: The file cannot be read, is not JSON, or does not validate.
    """
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidInputError(f"{path}: cannot read the file: {exc}") from None
    except json.JSONDecodeError as exc:
        raise InvalidInputError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno})") from None
    return parse_eval_summary(data, path)
