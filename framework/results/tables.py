"""The cells of a results table: success counts pooled over runs and tasks, best entries, notes.

A cell's success rate is the pooled ``successes / episodes`` of its runs over their evaluated tasks, with a
95% Wilson interval (:func:`~framework.evaluation.stats.wilson_interval`). Table 1 (kind ``main``) averages
over the split's unseen tasks: with the same number of episodes per task, as the benchmark evaluates, the
pooled rate equals the mean of the per-task rates.

Shapes (``table.kind``; see :class:`framework.config.schema.TableConfig`):

* ``main``: rows are the ``rows`` axis points, columns the crossed ``columns`` axis points (grid order).
* ``ablation``: rows are the ``rows`` axis points, one column pooled over the ``average`` axes.
* ``per_task``: rows are tasks (with their TIR) and an Average row, columns the ``rows`` axis points.
* ``flat`` (no ``table:`` block): one row per run.

Every grid axis with more than one label must be named by ``rows``, ``columns`` or ``average``, so that no
axis (seeds, splits) is pooled by accident. The best entry per column (per row for ``per_task``, where a
row is one setting) is marked among the cells shown when one cell alone holds it (a tie marks none); an
incomplete best keeps its dagger.
A cell without any evaluated episode is missing (an em dash); a cell with a partial evaluation
(``complete: false``), or with some of its runs missing, is incomplete (a dagger). Both list their runs in
:attr:`Table.missing` / :attr:`Table.partial`.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction

from framework.config.schema import TableConfig
from framework.core.errors import InvalidInputError, did_you_mean
from framework.evaluation.stats import wilson_interval
from framework.results.collect import ResultSet, RunResult

AVERAGE = "(average)"  # row key of the per_task table's Average row
ROW_FLAG = "‡"  # marks the note of a row whose runs were evaluated differently
SUCCESS = "success"  # column key of the one-column tables (ablation, flat)


@dataclass(frozen=True)
class Pool:
    """Episode counts pooled over runs (and tasks)."""

    successes: int = 0  # successful episodes
    episodes: int = 0  # evaluated episodes
    partial: tuple[str, ...] = ()  # contributing runs whose evaluation is incomplete
    missing: tuple[str, ...] = ()  # runs (or "run (task)") of the cell that have no evaluation of it

    @property
    def empty(self) -> bool:
        """No evaluated episode: the cell shows an em dash."""
        return self.episodes == 0

    @property
    def incomplete(self) -> bool:
        """Shown, but from a partial evaluation or without some of its runs: the cell has a dagger."""
        return not self.empty and bool(self.partial or self.missing)

    @property
    def rate(self) -> float | None:
        """Success rate as a fraction (None when empty)."""
        return None if self.empty else self.successes / self.episodes

    @property
    def interval(self) -> tuple[float, float]:
        """95% Wilson score interval of the rate, as fractions."""
        return wilson_interval(self.successes, self.episodes)

    def __add__(self, other: Pool) -> Pool:
        return Pool(
            self.successes + other.successes,
            self.episodes + other.episodes,
            _unique(self.partial + other.partial),
            _unique(self.missing + other.missing),
        )


@dataclass(frozen=True)
class Row:
    """One table row."""

    key: str  # axis label, task name, run name, or AVERAGE
    title: str  # display name
    ours: bool = False  # the proposed method's row (kind main / ablation)
    rule_before: bool = False  # a horizontal rule above it (before "ours" and the Average row)


@dataclass(frozen=True)
class Column:
    """One table column of cells."""

    key: str  # machine-readable id: "axis=label,axis=label", a method label, or SUCCESS
    levels: tuple[str, ...]  # display header, outermost level first
    ours: bool = False  # the proposed method's column (kind per_task)


@dataclass(frozen=True)
class Panel:
    """Per-task counts of one setting (a column of Table 1, or the whole table), for the per-task plots."""

    title: str  # the setting ("" when the table has one)
    methods: tuple[Row, ...]  # the compared methods (rows of Tables 1-2, columns of Table 3, runs)
    tasks: tuple[str, ...]  # evaluated tasks, first-seen order
    cells: dict[tuple[str, str], Pool]  # (method key, task) -> counts


@dataclass(frozen=True)
class Table:
    """A results table ready to render."""

    kind: str  # main | ablation | per_task | flat
    title: str  # caption (may be empty)
    source: str  # the experiment file or runs directory it was built from
    row_header: str  # header of the first column ("Method", "Task", "Run")
    rows: tuple[Row, ...]  # in display order
    columns: tuple[Column, ...]  # cell columns in display order
    cells: dict[tuple[str, str], Pool]  # (row key, column key) -> counts
    best: frozenset[tuple[str, str]]  # (row key, column key) of the best entries
    panels: tuple[Panel, ...]  # per-task counts for the plots
    ours: str | None = None  # the proposed method's label (None: not set or not in the table)
    tir: dict[str, float | None] | None = None  # per_task: TIR percent per row key; None: no TIR column
    notes: tuple[str, ...] = field(default=())  # further notes printed under the table

    @property
    def missing(self) -> tuple[str, ...]:
        """Runs (or "run (task)") without an evaluation, over every cell."""
        return _unique(name for pool in self.cells.values() for name in pool.missing)

    @property
    def partial(self) -> tuple[str, ...]:
        """Runs with a partial evaluation, over every cell."""
        return _unique(name for pool in self.cells.values() for name in pool.partial)


def _unique(names: Iterable[str]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(names))


# ----------------------------------------------------------------------------------------------- pooling


def pool_runs(runs: Sequence[RunResult], task: str | None = None, split: str | None = None) -> Pool:
    """Counts of ``runs`` over all their tasks, over one ``task``, or over the tasks of one ``split``.

    Args:
        runs: The runs of one cell.
        task: Only this task's episodes (None: every task of each summary).
        split: Only the tasks of this split (``"seen"`` | ``"unseen"``; None: every task).
    """
    total = Pool()
    for run in runs:
        summary = run.summary
        if summary is None:
            total += Pool(missing=(run.name,))
            continue
        if split is not None and task is None:
            pooled = summary.split_counts(split)
            if pooled is None:
                total += Pool(missing=(f"{run.name} ({split} tasks)",))
                continue
            successes, episodes = pooled.successes, pooled.episodes
        elif task is None:
            successes, episodes = summary.successes, summary.episodes
        elif task in summary.tasks:
            successes, episodes = summary.tasks[task].successes, summary.tasks[task].episodes
        else:
            total += Pool(missing=(f"{run.name} ({task})",))
            continue
        total += Pool(successes, episodes, partial=() if summary.complete else (run.name,))
    return total


def _tasks_of(runs: Iterable[RunResult]) -> tuple[str, ...]:
    return _unique(task for run in runs if run.summary for task in run.summary.tasks)


def _best(cells: Mapping[tuple[str, str], Pool], groups: Iterable[list[tuple[str, str]]]) -> frozenset:
    """The key holding the highest rate in each group, where one cell alone holds it (empty cells never).

    A tie marks nothing: when two or more cells share the top rate (five methods at 0 of 4, say), no entry
    is the best one.
    """
    best = set()
    for keys in groups:
        eligible = [k for k in keys if not cells[k].empty]
        if not eligible:
            continue
        top = max(Fraction(cells[k].successes, cells[k].episodes) for k in eligible)
        holders = [k for k in eligible if Fraction(cells[k].successes, cells[k].episodes) == top]
        if len(holders) == 1:
            best.add(holders[0])
    return frozenset(best)


# ----------------------------------------------------------------------------------------------- axes


def _axes(results: ResultSet) -> dict[str, list[str]]:
    """``{axis: labels}`` over all runs: grid order, or ``table.labels`` order then path order (a folder)."""
    axes: dict[str, list[str]] = {}
    for run in results.runs:
        for axis, label in run.labels.items():
            axes.setdefault(axis, [])
            if label not in axes[axis]:
                axes[axis].append(label)
    if not results.grid_order and results.table is not None:
        order = list(results.table.labels)
        for labels in axes.values():
            labels.sort(key=lambda label: order.index(label) if label in order else len(order))
    return axes


def _check_axes(results: ResultSet, table: TableConfig, axes: dict[str, list[str]]) -> None:
    where = f"{results.source}: table"
    named = {"rows": [table.rows], "columns": table.columns, "average": table.average}
    seen: dict[str, str] = {}
    for key, names in named.items():
        for name in names:
            if name not in axes:
                known = f"; grid axes: {', '.join(axes)}" if axes else "; the runs have no grid axes"
                raise InvalidInputError(
                    f"{where}.{key}: {name!r} is not a grid axis{did_you_mean(name, axes)}{known}"
                )
            if name in seen:
                raise InvalidInputError(
                    f"{where}.{key}: axis {name!r} is already named by table.{seen[name]}"
                )
            seen[name] = key
    if table.columns and table.kind != "main":
        raise InvalidInputError(f"{where}.columns: only kind main has column axes (kind is {table.kind})")
    for axis, labels in axes.items():
        if axis not in seen and len(labels) > 1:
            raise InvalidInputError(
                f"{where}.average: grid axis {axis!r} has {len(labels)} labels ({', '.join(labels)}) but is "
                "named by neither table.rows, table.columns nor table.average; add it to table.average to "
                "pool over it"
            )
    for run in results.runs:
        absent = [axis for axis in seen if axis not in run.labels]
        if absent:
            raise InvalidInputError(f"{run.run_dir}: run {run.name!r} has no label for axis {absent[0]!r}")


def _select(runs: Iterable[RunResult], point: Mapping[str, str]) -> list[RunResult]:
    return [run for run in runs if all(run.labels.get(axis) == label for axis, label in point.items())]


def _describe(point: Mapping[str, str]) -> str:
    return "no run with " + ",".join(f"{axis}={label}" for axis, label in point.items())


def _cell(
    runs: Sequence[RunResult], point: Mapping[str, str], task: str | None = None, split: str | None = None
) -> Pool:
    return pool_runs(runs, task, split) if runs else Pool(missing=(_describe(point),))


# ------------------------------------------------------------------------------------ splits and checks

SPLIT_TITLES = {"seen": "Seen tasks", "unseen": "Unseen tasks"}  # column headers of the split columns
COMPARED_SETTINGS = ("checkpoint_step", "executed_steps", "max_steps", "episodes", "seed")  # within a row


def splits_of(runs: Iterable[RunResult]) -> tuple[str, ...]:
    """The task splits the runs' evaluations cover, seen first (two: the tables show them side by side)."""
    found = {c.split for run in runs if run.summary for c in run.summary.tasks.values()}
    return tuple(sorted(found, key=lambda split: split != "seen"))


def _split_columns(base: Column, splits: Sequence[str]) -> list[tuple[Column, str | None]]:
    """``base`` itself (one split or none), or one column per split under it."""
    if len(splits) < 2:
        return [(base, None)]
    out = []
    for split in splits:
        key = f"split={split}" if base.key == SUCCESS else f"{base.key},split={split}"
        levels = (SPLIT_TITLES[split],) if base.key == SUCCESS else (*base.levels, SPLIT_TITLES[split])
        out.append((Column(key, levels, base.ours), split))
    return out


def check_demos(results: ResultSet) -> None:
    """Refuse a run whose evaluation used other demos than its config (its cell would claim them).

    Raises:
        InvalidInputError: e.g. a same-embodiment-demo cell filled from a cross-embodiment evaluation.
    """
    for run in results.runs:
        summary = run.summary
        if summary is None or summary.demos is None or run.demos is None or summary.demos == run.demos:
            continue
        raise InvalidInputError(
            f"{summary.path}: demos: run {run.name!r} asks for {run.demos!r} demos (its config's eval.demos) "
            f"but was evaluated with {summary.demos!r} demos, so its cell would claim an evaluation it does "
            f"not hold; re-evaluate it: dcvla eval {run.run_dir} --demos {run.demos} --overwrite"
        )


def row_setting_notes(rows: Sequence[Row], runs_of_row: Mapping[str, Sequence[RunResult]]) -> list[str]:
    """A note for every row whose runs were evaluated with different settings or checkpoint steps."""
    notes = []
    for row in rows:
        runs = [run for run in runs_of_row.get(row.key, ()) if run.summary is not None]
        for key in COMPARED_SETTINGS:
            values: dict[str, list[str]] = {}
            for run in runs:
                value = (
                    run.summary.checkpoint_step if key == "checkpoint_step" else run.summary.settings.get(key)
                )
                values.setdefault(repr(value), []).append(run.name)
            if len(values) > 1:
                detail = "; ".join(f"{value}: {', '.join(names)}" for value, names in values.items())
                notes.append(
                    f"{ROW_FLAG} {row.title}: its runs were evaluated with different {key} ({detail})"
                )
    return notes


# ----------------------------------------------------------------------------------------------- shapes


def build_table(results: ResultSet, tir: Mapping[str, float] | None = None) -> Table:
    """Arrange the runs' evaluations as their table block says (a flat list without one).

    Args:
        results: The runs (see :func:`framework.results.collect.collect_results`).
        tir: ``{task: TIR percent}`` for the per_task table's TIR column (None, or none of its tasks: no
            TIR column).

    Raises:
        InvalidInputError: The table block names an axis the grid does not have, names one axis twice,
            leaves an axis with several labels unnamed, or gives columns to a kind other than main.
    """
    table = results.table
    if table is None:
        return _flat(results)
    axes = _axes(results)
    _check_axes(results, table, axes)
    check_demos(results)
    build = {"main": _main, "ablation": _ablation, "per_task": _per_task}[table.kind]
    built = build(results, table, axes, tir)
    if table.kind == "per_task":
        return built
    runs_of_row = {row.key: _select(results.runs, {table.rows: row.key}) for row in built.rows}
    notes = row_setting_notes(built.rows, runs_of_row)
    return dataclasses.replace(built, notes=(*built.notes, *notes)) if notes else built


def _display(table: TableConfig, label: str) -> str:
    return table.labels.get(label, label)


def _method_rows(table: TableConfig, labels: Sequence[str]) -> tuple[Row, ...]:
    rows = []
    for i, label in enumerate(labels):
        ours = label == table.ours
        rows.append(Row(label, _display(table, label), ours=ours, rule_before=ours and i > 0))
    return tuple(rows)


def _row_header(table: TableConfig) -> str:
    """The first column's header: ``labels[rows]``, else "Method" as in the paper."""
    return table.labels.get(table.rows, "Method")


def _ours(table: TableConfig, labels: Sequence[str]) -> str | None:
    return table.ours if table.ours in labels else None


def _panel(title: str, methods: Sequence[Row], runs_of: Mapping[str, list[RunResult]]) -> Panel:
    tasks = _tasks_of(run for runs in runs_of.values() for run in runs)
    cells = {(m.key, task): pool_runs(runs_of[m.key], task) for m in methods for task in tasks}
    return Panel(title, tuple(methods), tasks, cells)


def _main(results: ResultSet, table: TableConfig, axes: dict, tir: Mapping | None) -> Table:
    rows = _method_rows(table, axes[table.rows])
    points = [
        dict(zip(table.columns, combo, strict=True))
        for combo in itertools.product(*(axes[a] for a in table.columns))
    ]
    bases = [
        Column(
            ",".join(f"{a}={label}" for a, label in point.items()) or SUCCESS,
            tuple(_display(table, v) for v in point.values()) or ("Success rate",),
        )
        for point in points
    ]
    splits = splits_of(results.runs)
    columns_out: list[Column] = []
    cells, panels = {}, []
    for base, point in zip(bases, points, strict=True):
        runs_of = {}
        for row in rows:
            where = {table.rows: row.key, **point}
            runs_of[row.key] = _select(results.runs, where)
        for column, split in _split_columns(base, splits):
            columns_out.append(column)
            for row in rows:
                where = {table.rows: row.key, **point}
                cells[row.key, column.key] = _cell(runs_of[row.key], where, split=split)
        panels.append(_panel(" / ".join(base.levels) if point else "", rows, runs_of))
    columns = tuple(columns_out)
    best = _best(cells, ([(r.key, c.key) for r in rows] for c in columns))
    return Table(
        "main",
        table.title,
        results.source,
        _row_header(table),
        rows,
        columns,
        cells,
        best,
        tuple(panels),
        ours=_ours(table, axes[table.rows]),
    )


def _ablation(results: ResultSet, table: TableConfig, axes: dict, tir: Mapping | None) -> Table:
    rows = _method_rows(table, axes[table.rows])
    columns = _split_columns(Column(SUCCESS, ("Success rate",)), splits_of(results.runs))
    cells, runs_of = {}, {}
    for row in rows:
        where = {table.rows: row.key}
        runs_of[row.key] = _select(results.runs, where)
        for column, split in columns:
            cells[row.key, column.key] = _cell(runs_of[row.key], where, split=split)
    best = _best(cells, ([(r.key, c.key) for r in rows] for c, _ in columns))
    panel = _panel("", rows, runs_of)
    return Table(
        "ablation",
        table.title,
        results.source,
        _row_header(table),
        rows,
        tuple(c for c, _ in columns),
        cells,
        best,
        (panel,),
        ours=_ours(table, axes[table.rows]),
    )


def _per_task(results: ResultSet, table: TableConfig, axes: dict, tir: Mapping | None) -> Table:
    methods = _method_rows(table, axes[table.rows])
    columns = tuple(Column(m.key, (m.title,), ours=m.ours) for m in methods)
    runs_of = {m.key: _select(results.runs, {table.rows: m.key}) for m in methods}
    tasks = _tasks_of(results.runs)
    seen = {
        task
        for run in results.runs
        if run.summary
        for task, counts in run.summary.tasks.items()
        if counts.split == "seen"
    }
    mark = len(splits_of(results.runs)) > 1  # both splits: the seen tasks' rows say so
    titles = {task: f"{task} (seen)" if mark and task in seen else task for task in tasks}
    rows = (*(Row(task, titles[task]) for task in tasks), Row(AVERAGE, "Average", rule_before=bool(tasks)))
    cells: dict[tuple[str, str], Pool] = {}
    for m in methods:
        where = {table.rows: m.key}
        for task in tasks:
            cells[task, m.key] = _cell(runs_of[m.key], where, task)
        average = sum((cells[task, m.key] for task in tasks), Pool())
        cells[AVERAGE, m.key] = average if tasks else _cell(runs_of[m.key], where)
    best = _best(cells, ([(r.key, c.key) for c in columns] for r in rows))
    panel = Panel("", methods, tasks, {(m.key, task): cells[task, m.key] for m in methods for task in tasks})
    tir_column = None
    if tir is not None and any(task in tir for task in tasks):  # no TIR column for other benchmarks
        tir_column = {task: tir.get(task) for task in tasks}
        known = [value for value in tir_column.values() if value is not None]
        tir_column[AVERAGE] = sum(known) / len(known) if known else None
    return Table(
        "per_task",
        table.title,
        results.source,
        "Task",
        rows,
        columns,
        cells,
        best,
        (panel,),
        ours=_ours(table, axes[table.rows]),
        tir=tir_column,
    )


def _flat(results: ResultSet) -> Table:
    check_demos(results)
    rows = tuple(Row(run.name, run.name) for run in results.runs)
    columns = _split_columns(Column(SUCCESS, ("Success rate",)), splits_of(results.runs))
    cells = {
        (run.name, column.key): pool_runs([run], split=split)
        for run in results.runs
        for column, split in columns
    }
    best = _best(cells, ([(r.key, c.key) for r in rows] for c, _ in columns))
    panel = _panel("", rows, {run.name: [run] for run in results.runs})
    return Table("flat", "", results.source, "Run", rows, tuple(c for c, _ in columns), cells, best, (panel,))
