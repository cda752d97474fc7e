"""Success against training steps: ``dcvla analyze learning RUN_DIR [RUN_DIR ...]``.

A run's evaluations at several checkpoints are ``RUN_DIR/eval_checkpoints/step_XXXXXXXX/summary.json``
(``dcvla eval RUN_DIR --checkpoint STEP``) and ``RUN_DIR/eval/summary.json`` (the latest checkpoint). Each
becomes one point per split (seen / unseen tasks) and per task: successes over episodes with its 95%
Wilson interval. The plot (PNG, atomic) has one panel per split, one line per run with its interval as a
band, and thin lines per task.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from framework.core.errors import InvalidInputError
from framework.evaluation.records import CHECKPOINT_EVALS
from framework.evaluation.stats import wilson_interval
from framework.results.summary import EvalSummary, load_eval_summary, load_summary_file


@dataclass(frozen=True)
class CurvePoint:
    """One evaluated checkpoint of one run, pooled over the tasks of one split (or one task)."""

    run: str  # the run directory's name
    step: int  # training step of the checkpoint
    split: str  # "seen" | "unseen"
    task: str | None  # None: pooled over the split's tasks
    successes: int  # successful episodes
    episodes: int  # evaluated episodes
    complete: bool  # the evaluation ran every episode it selected

    @property
    def rate(self) -> float:
        """Success rate (fraction)."""
        return self.successes / self.episodes if self.episodes else 0.0

    @property
    def interval(self) -> tuple[float, float]:
        """95% Wilson interval (fractions)."""
        return wilson_interval(self.successes, self.episodes)

    def to_json(self) -> dict[str, Any]:
        """The point as a JSON object (rates in percent)."""
        low, high = self.interval
        return {
            "run": self.run,
            "step": self.step,
            "split": self.split,
            "task": self.task,
            "successes": self.successes,
            "episodes": self.episodes,
            "success_rate": round(100 * self.rate, 2),
            "ci": [round(100 * low, 2), round(100 * high, 2)],
            "complete": self.complete,
        }


def run_summaries(run_dir: Path) -> list[EvalSummary]:
    """Every evaluation of a run (checkpoint evaluations and the latest), by checkpoint step.

    Raises:
        InvalidInputError: No evaluation at all, or one without its checkpoint step.
    """
    run_dir = Path(run_dir)
    found: list[EvalSummary] = []
    for folder in sorted((run_dir / CHECKPOINT_EVALS).glob("step_*")):
        path = folder / "summary.json"
        if path.is_file():
            found.append(load_summary_file(path))
    latest = load_eval_summary(run_dir)
    if latest is not None:
        found.append(latest)
    if not found:
        raise InvalidInputError(
            f"{run_dir}: no evaluation (eval/summary.json or {CHECKPOINT_EVALS}/step_*/summary.json); "
            "run dcvla eval RUN_DIR [--checkpoint STEP]"
        )
    for summary in found:
        if summary.checkpoint_step is None:
            raise InvalidInputError(f"{summary.path}: checkpoint_step: required to place it on the curve")
    by_step: dict[int, EvalSummary] = {}
    for summary in found:  # the latest evaluation and a checkpoint evaluation of the same step: the larger
        step = int(summary.checkpoint_step)  # type: ignore[arg-type]
        if step not in by_step or summary.episodes > by_step[step].episodes:
            by_step[step] = summary
    return [by_step[step] for step in sorted(by_step)]


def curve_points(run_dirs: Sequence[Path]) -> list[CurvePoint]:
    """The points of every run: per checkpoint, per split (pooled) and per task."""
    points = []
    for run_dir in run_dirs:
        name = Path(run_dir).name
        for summary in run_summaries(Path(run_dir)):
            step = int(summary.checkpoint_step)  # type: ignore[arg-type]
            for split in summary.splits:
                pooled = summary.split_counts(split)
                assert pooled is not None  # summary.splits lists only the splits its tasks have
                points.append(
                    CurvePoint(name, step, split, None, pooled.successes, pooled.episodes, summary.complete)
                )
                for task, c in summary.tasks.items():
                    if c.split == split:
                        points.append(
                            CurvePoint(name, step, split, task, c.successes, c.episodes, summary.complete)
                        )
    return points


def format_points(points: Sequence[CurvePoint]) -> str:
    """A plain-text table: run, step, split, task, success with its interval and n."""
    lines = [f"{'run':28s} {'step':>6s} {'split':6s} {'task':22s} success [95% CI] n"]
    for p in points:
        low, high = p.interval
        mark = "" if p.complete else " (partial)"
        lines.append(
            f"{p.run:28s} {p.step:6d} {p.split:6s} {p.task or '(all)':22s} {100 * p.rate:5.1f}% "
            f"[{100 * low:.1f}, {100 * high:.1f}] n={p.episodes}{mark}"
        )
    return "\n".join(lines)


def plot_learning_curves(points: Sequence[CurvePoint], path: Path) -> Path | None:
    """Success vs step, one panel per split (PNG, atomic); None when there is nothing to plot."""
    from matplotlib.figure import Figure

    from framework.results.plots import save_png

    splits = [s for s in ("seen", "unseen") if any(p.split == s for p in points)]
    if not splits:
        return None
    figure = Figure(figsize=(5.5 * len(splits), 4.0))
    axes = figure.subplots(1, len(splits), squeeze=False)[0]
    runs = list(dict.fromkeys(p.run for p in points))
    for ax, split in zip(axes, splits, strict=True):
        for i, run in enumerate(runs):
            color = f"C{i % 10}"
            pooled = sorted(
                (p for p in points if p.run == run and p.split == split and p.task is None),
                key=lambda p: p.step,
            )
            if not pooled:
                continue
            steps = [p.step for p in pooled]
            ax.plot(steps, [100 * p.rate for p in pooled], "o-", color=color, label=f"{run} (all tasks)")
            ax.fill_between(
                steps,
                [100 * p.interval[0] for p in pooled],
                [100 * p.interval[1] for p in pooled],
                color=color,
                alpha=0.15,
            )
            tasks = list(
                dict.fromkeys(p.task for p in points if p.run == run and p.split == split and p.task)
            )
            for k, task in enumerate(tasks):
                per_task = sorted(
                    (p for p in points if p.run == run and p.task == task), key=lambda p: p.step
                )
                ax.plot(
                    [p.step for p in per_task],
                    [100 * p.rate for p in per_task],
                    linestyle=(0, (1 + k, 2)),
                    color=color,
                    linewidth=0.9,
                    label=f"{run}: {task}",
                )
        ax.set_title(f"{split} tasks")
        ax.set_xlabel("training step")
        ax.set_ylabel("success rate (%)")
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    figure.suptitle("Success vs training steps (band: 95% Wilson interval of the pooled rate)", fontsize=9)
    return save_png(figure, path)
