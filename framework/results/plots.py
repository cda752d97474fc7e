"""Plots of a results table (PNG, written atomically): per-task success bars, and TIR against the gain.

* ``<stem>_per_task.png``: for each setting (a column of Table 1; the whole table otherwise), grouped bars
  of every method's per-task success rate with 95% Wilson error bars, each labelled with its count
  (successes/episodes, so that a 0 of 4 reads as such); incomplete cells are hatched, and a method without
  any evaluated cell keeps its legend entry, marked "(not evaluated)".
* ``<stem>_tir_gain.png``: per setting, each task's TIR (x, percent) against the gain of ``ours`` over the
  strongest other method on that task (y, percentage points), labelled with the task, and Spearman's rho
  (one-sided p for rho < 0) when there are at least three tasks.

The figures are drawn on :class:`matplotlib.figure.Figure` directly (the Agg canvas, no pyplot state).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from framework.core.atomic import atomic_write_file
from framework.results.tables import Panel, Pool, Table
from framework.results.tir_analysis import GAIN_DECIMALS, MIN_TASKS, spearman_negative

DPI = 120  # resolution of the PNG files


def save_png(figure: object, path: Path) -> Path:
    """Write a matplotlib figure to ``path`` as PNG (atomically, :data:`DPI`); returns ``path``."""
    atomic_write_file(path, lambda tmp: figure.savefig(tmp, format="png", dpi=DPI, bbox_inches="tight"))
    return path


def _has_data(panel: Panel) -> bool:
    return any(not pool.empty for pool in panel.cells.values())


NOT_EVALUATED = " (not evaluated)"  # appended to the legend entry of a method without a bar in the panel


def plot_per_task(table: Table, path: Path) -> Path | None:
    """Grouped per-task bars of the panels with per-task data; returns ``path`` (None: nothing to plot)."""
    figure = per_task_figure(table)
    return None if figure is None else save_png(figure, path)


def per_task_figure(table: Table) -> object | None:
    """The figure of :func:`plot_per_task`: one axes per panel with data (None: no panel has any).

    Every method keeps its legend entry and colour, so the colours of a partly evaluated grid match those
    of the finished one; a method with no evaluated cell in a panel is labelled :data:`NOT_EVALUATED`.
    """
    from matplotlib.figure import Figure

    panels = [panel for panel in table.panels if _has_data(panel)]
    if not panels:
        return None
    slots = max(len(p.tasks) * (len(p.methods) + 1) for p in panels)  # bars and gaps of the widest panel
    width = min(30.0, max(6.0, 0.3 * slots + 2))
    figure = Figure(figsize=(width, 3.4 * len(panels)), layout="constrained")
    axes = figure.subplots(len(panels), 1, squeeze=False)[:, 0]
    for ax, panel in zip(axes, panels, strict=True):
        bar = 0.8 / max(len(panel.methods), 1)
        for i, method in enumerate(panel.methods):
            xs, heights, errors, hatches, tops, labels = [], [], ([], []), [], [], []
            for t, task in enumerate(panel.tasks):
                pool: Pool = panel.cells[method.key, task]
                if pool.empty:
                    continue
                low, high = pool.interval
                xs.append(t - 0.4 + bar * (i + 0.5))
                heights.append(100 * pool.rate)
                errors[0].append(max(0.0, 100 * (pool.rate - low)))
                errors[1].append(max(0.0, 100 * (high - pool.rate)))
                hatches.append("//" if pool.incomplete else "")
                tops.append(100 * high)
                labels.append(f"{pool.successes}/{pool.episodes}")
            bars = ax.bar(
                xs,
                heights,
                bar,
                yerr=errors,
                capsize=2,
                label=method.title if xs else method.title + NOT_EVALUATED,
                edgecolor="black",
                linewidth=1.2 if method.ours else 0.3,
                error_kw={"elinewidth": 0.8},
            )
            for patch, hatch in zip(bars, hatches, strict=True):
                patch.set_hatch(hatch)
            for x, top, label in zip(xs, tops, labels, strict=True):  # counts stay legible at low rates
                ax.text(x, top + 1.5, label, ha="center", va="bottom", rotation=90, fontsize="xx-small")
        ax.set_xticks(range(len(panel.tasks)), panel.tasks, rotation=30, ha="right")
        ax.set_ylim(0, 118)  # room for the count labels above a full bar
        ax.set_ylabel("success rate (%)")
        ax.set_title(panel.title or table.title or "per-task success (95% Wilson intervals)")
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return figure


def tir_gains(panel: Panel, ours: str, tir: Mapping[str, float]) -> list[tuple[str, float, float]]:
    """``(task, TIR, gain in percentage points)`` of ``ours`` over the strongest other method per task.

    Tasks without a TIR, without an ``ours`` rate or without any other method's rate are left out.
    """
    points = []
    for task in panel.tasks:
        mine = panel.cells.get((ours, task))
        others = [panel.cells[m.key, task] for m in panel.methods if m.key != ours]
        rates = [pool.rate for pool in others if not pool.empty]
        if task in tir and mine is not None and not mine.empty and rates:
            points.append((task, tir[task], round(100 * (mine.rate - max(rates)), GAIN_DECIMALS)))
    return points


def plot_tir_gain(table: Table, tir: Mapping[str, float] | None, path: Path) -> Path | None:
    """TIR against ``ours``'s per-task gain, one panel per setting; None without ``ours``, TIR or points."""
    from matplotlib.figure import Figure

    if table.ours is None or not tir:
        return None
    series = [(panel, tir_gains(panel, table.ours, tir)) for panel in table.panels]
    series = [(panel, points) for panel, points in series if points]
    if not series:
        return None
    ours_title = next(m.title for m in series[0][0].methods if m.key == table.ours)
    figure = Figure(figsize=(6.0, 4.2 * len(series)), layout="constrained")
    axes = figure.subplots(len(series), 1, squeeze=False)[:, 0]
    for ax, (panel, points) in zip(axes, series, strict=True):
        xs = [x for _, x, _ in points]
        ys = [y for _, _, y in points]
        ax.scatter(xs, ys, zorder=3)
        for task, x, y in points:
            ax.annotate(task, (x, y), textcoords="offset points", xytext=(4, 3), fontsize="x-small")
        ax.axhline(0, color="gray", linewidth=0.8)
        if min(xs) > 0 and max(xs) / min(xs) > 10:
            ax.set_xscale("log")
        title = panel.title or table.title or "TIR vs per-task gain"
        if len(points) >= MIN_TASKS:
            c = spearman_negative(xs, ys)
            if c.rho is not None:
                title += f"\nSpearman rho = {c.rho:+.2f} (one-sided p = {c.p:.2g}, {len(points)} tasks)"
        ax.set_title(title, fontsize="medium")
        ax.set_xlabel("target interaction ratio, TIR (%)")
        ax.set_ylabel(f"gain of {ours_title} over the\nstrongest other method (pp)")
    return save_png(figure, path)


def write_plots(table: Table, tir: Mapping[str, float] | None, directory: Path, stem: str) -> list[Path]:
    """Write the plots that have data into ``directory`` as ``<stem>_per_task.png`` / ``<stem>_tir_gain.png``.

    Returns:
        The files written.
    """
    written = [
        plot_per_task(table, directory / f"{stem}_per_task.png"),
        plot_tir_gain(table, tir, directory / f"{stem}_tir_gain.png"),
    ]
    return [path for path in written if path is not None]
