r"""Rendering a :class:`~framework.results.tables.Table` as GitHub markdown, LaTeX (booktabs) or CSV.

Cells read ``23.0% [18.1, 28.7] n=250``: the success rate, its 95% Wilson interval and the episode count,
all rates in percent. The best entry is bold; an incomplete cell (a partial evaluation, or some of its runs
missing) carries a dagger; a cell without evaluated episodes is an em dash. Markdown and LaTeX list the
missing and partial runs under the table; CSV has no room for notes (:func:`table_notes` gives them).

CSV: one row per cell (``row, column, successes, episodes, success_rate, ci_low, ci_high, best, partial``;
rates in percent, empty for a missing cell; ``best`` and ``partial`` (the dagger) are 0 or 1), except for
``per_task`` tables, whose CSV is the input of ``dcvla analyze tir``: ``task, method, success_rate, tir``
(percent), one row per evaluated cell.

LaTeX: text is escaped, except a display label containing a backslash, which is taken as LaTeX as it is
(``"\textsc{SeeTraceAct} (Ours)"``).
"""

from __future__ import annotations

import csv
import io
import itertools
from collections.abc import Sequence

from framework.results import FORMATS
from framework.results.tables import AVERAGE, Pool, Table

EM_DASH = "—"  # a missing cell (markdown)
DAGGER = "†"  # an incomplete cell (markdown)
ANALYSIS_COLUMNS = ("task", "method", "success_rate", "tir")  # the CSV that `dcvla analyze tir` reads
CELL_COLUMNS = (
    "row",
    "column",
    "successes",
    "episodes",
    "success_rate",
    "ci_low",
    "ci_high",
    "best",
    "partial",
)


def render_table(table: Table, fmt: str) -> str:
    """The table as text in ``fmt`` (one of :data:`FORMATS`), ending with a newline."""
    if fmt == "md":
        return render_markdown(table)
    if fmt == "latex":
        return render_latex(table)
    if fmt == "csv":
        return render_analysis_csv(table) if table.kind == "per_task" else render_cells_csv(table)
    raise ValueError(f"unknown format {fmt!r}; known: {', '.join(FORMATS)}")


def table_notes(table: Table) -> list[str]:
    """Plain-text lines explaining the cells and naming the missing and partial runs."""
    best = "per row" if table.kind == "per_task" else "per column"
    lines = [f"Success rate [95% Wilson interval] n=episodes, in percent; best {best} in bold."]
    if any(pool.incomplete for pool in table.cells.values()):
        lines.append(f"{DAGGER} incomplete: a partial evaluation, or some of the cell's runs missing.")
    if table.partial:
        lines.append(f"Partial evaluations (complete: false): {', '.join(table.partial)}")
    if table.missing:
        lines.append(f"Missing evaluations ({EM_DASH} where a cell has none): {', '.join(table.missing)}")
    return lines + list(table.notes)


def _pct(fraction: float) -> str:
    return f"{100 * fraction:.1f}"


def _tir_text(table: Table, row_key: str) -> str | None:
    if table.tir is None:
        return None
    value = table.tir.get(row_key)
    return f"{value:.3f}" if value is not None else EM_DASH


# ----------------------------------------------------------------------------------------------- markdown


def _md_cell(pool: Pool, best: bool) -> str:
    if pool.empty:
        return EM_DASH
    rate = f"{_pct(pool.rate)}%"
    rate = f"**{rate}**" if best else rate
    low, high = pool.interval
    return f"{rate}{DAGGER if pool.incomplete else ''} [{_pct(low)}, {_pct(high)}] n={pool.episodes}"


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def render_markdown(table: Table) -> str:
    """GitHub markdown: multi-level column headers are joined with " / "; notes follow the table."""
    header = [table.row_header] + [" / ".join(c.levels) for c in table.columns]
    if table.tir is not None:
        header.append("TIR (%)")
    lines = [f"**{_md_escape(table.title)}**", ""] if table.title else []
    lines.append("| " + " | ".join(_md_escape(h) for h in header) + " |")
    lines.append("|" + "|".join([":---"] + [":---:"] * (len(header) - 1)) + "|")
    for row in table.rows:
        title = f"**{row.title}**" if row.key == AVERAGE else row.title
        cells = [_md_cell(table.cells[row.key, c.key], (row.key, c.key) in table.best) for c in table.columns]
        tir = _tir_text(table, row.key)
        lines.append("| " + " | ".join([_md_escape(title), *cells, *([tir] if tir else [])]) + " |")
    lines.append("")
    lines += [f"{line}  " for line in table_notes(table)]
    return "\n".join(lines).rstrip() + "\n"


# ----------------------------------------------------------------------------------------------- latex

_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}


def latex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped."""
    return "".join(_LATEX_SPECIAL.get(char, char) for char in text)


def _label(text: str) -> str:
    """A display label: LaTeX as it is when it holds a backslash, else escaped."""
    return text if "\\" in text else latex_escape(text)


def _latex_cell(pool: Pool, best: bool) -> str:
    if pool.empty:
        return "---"
    rate = f"{_pct(pool.rate)}\\%"
    rate = f"\\textbf{{{rate}}}" if best else rate
    dagger = "$^\\dagger$" if pool.incomplete else ""
    low, high = pool.interval
    return f"{rate}{dagger} {{\\scriptsize[{_pct(low)}, {_pct(high)}], n={pool.episodes}}}"


def _header_rows(levels: Sequence[tuple[str, ...]], offset: int) -> list[str]:
    """Spanning header rows (all levels but the last) with their cmidrules; ``offset``: columns before."""
    lines = []
    depth = len(levels[0]) if levels else 0
    for level in range(depth - 1):
        cells, rules, start = [], [], offset + 1
        for key, group in itertools.groupby(levels, key=lambda lv: lv[: level + 1]):
            width = len(list(group))
            cells.append(
                f"\\multicolumn{{{width}}}{{c}}{{{_label(key[-1])}}}" if width > 1 else _label(key[-1])
            )
            rules.append(f"\\cmidrule(lr){{{start}-{start + width - 1}}}")
            start += width
        lines.append("& " * offset + " & ".join(cells) + " \\\\")
        lines.append(" ".join(rules))
    return lines


def render_latex(table: Table) -> str:
    """A booktabs ``table`` environment like the paper's, notes in a footnote-size paragraph below."""
    extra = 1 if table.tir is not None else 0
    spec = "l" + "c" * (len(table.columns) + extra)
    body = ["\\toprule"]
    body += _header_rows([c.levels for c in table.columns], 1)
    last = [_label(c.levels[-1]) for c in table.columns] + (["TIR (\\%)"] if extra else [])
    body.append(" & ".join([_label(table.row_header), *last]) + " \\\\")
    body.append("\\midrule")
    for row in table.rows:
        if row.rule_before:
            body.append("\\midrule")
        cells = [
            _latex_cell(table.cells[row.key, c.key], (row.key, c.key) in table.best) for c in table.columns
        ]
        tir = _tir_text(table, row.key)
        tir = "---" if tir == EM_DASH else tir
        body.append(" & ".join([_label(row.title), *cells, *([tir] if tir else [])]) + " \\\\")
    body.append("\\bottomrule")
    lines = ["\\begin{table}[t]", "  \\centering", "  \\begin{small}", f"    \\begin{{tabular}}{{{spec}}}"]
    lines += [f"      {line}" for line in body]
    lines += ["    \\end{tabular}", "  \\end{small}"]
    if table.title:
        lines.append(f"  \\caption{{{_label(table.title)}}}")
    notes = [
        latex_escape(n).replace(DAGGER, "$^\\dagger$").replace(EM_DASH, "---") for n in table_notes(table)
    ]
    lines.append("  \\par\\smallskip{\\footnotesize " + " \\\\\n  ".join(notes) + "}")
    lines.append("\\end{table}")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------- csv


def _csv(rows: Sequence[Sequence[object]]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerows(rows)
    return buffer.getvalue()


def _number(value: float) -> str:
    return f"{value:.10g}"


def render_cells_csv(table: Table) -> str:
    """One row per cell (see the module docstring); rates and interval bounds in percent."""
    rows: list[Sequence[object]] = [CELL_COLUMNS]
    for row in table.rows:
        for column in table.columns:
            pool = table.cells[row.key, column.key]
            best = int((row.key, column.key) in table.best)
            if pool.empty:
                rows.append([row.key, column.key, 0, 0, "", "", "", best, 0])
                continue
            low, high = pool.interval
            numbers = [_number(100 * x) for x in (pool.rate, low, high)]
            rows.append(
                [row.key, column.key, pool.successes, pool.episodes, *numbers, best, int(pool.incomplete)]
            )
    return _csv(rows)


def render_analysis_csv(table: Table) -> str:
    """``task, method, success_rate, tir`` (percent) of a per_task table, for ``dcvla analyze tir``.

    Missing cells and the Average row are left out; a task without a TIR has an empty ``tir``.
    """
    rows: list[Sequence[object]] = [ANALYSIS_COLUMNS]
    for row in table.rows:
        if row.key == AVERAGE:
            continue
        tir = (table.tir or {}).get(row.key)
        for column in table.columns:
            pool = table.cells[row.key, column.key]
            if not pool.empty:
                rows.append(
                    [row.key, column.key, _number(100 * pool.rate), "" if tir is None else _number(tir)]
                )
    return _csv(rows)
