"""Is a method's gain larger on precision-sensitive tasks? Spearman's rho of TIR and the per-task gain.

The paper (§4.3) compares the target interaction ratio (TIR) of each task with the per-task gain of
SeeTraceAct over each baseline, with a one-sided Spearman rank correlation test (a smaller TIR marks a
more precision-sensitive task, so the hypothesis is a negative correlation), and also over the per-task
strongest baseline (the highest success rate among the other methods on that task).

Input: a CSV with the columns ``task, method, success_rate, tir`` (percent; one row per task and method;
TIR may repeat on every row of a task but must agree). ``dcvla table --format csv`` writes it for a
``per_task`` table. Gains are rounded to 1e-9 percentage points before ranking, so that equal gains stay
tied despite floating-point noise (``83.3 - 64.8`` and ``72.2 - 53.7``).
"""

from __future__ import annotations

import csv
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from framework.core.errors import InvalidInputError, did_you_mean

COLUMNS = ("task", "method", "success_rate", "tir")  # the CSV's required columns
STRONGEST = "strongest"  # key of the comparison with the per-task strongest other method
MIN_TASKS = 3  # fewest tasks a rank correlation is computed over
GAIN_DECIMALS = 9  # gains are rounded to this many decimals (percentage points) before ranking


@dataclass(frozen=True)
class PerTaskResults:
    """Per-task success rates of several methods, and each task's TIR."""

    source: str  # the CSV file (names the errors)
    tasks: tuple[str, ...]  # in first-seen order
    methods: tuple[str, ...]  # in first-seen order
    rates: dict[str, dict[str, float]]  # {method: {task: success rate, percent}}
    tir: dict[str, float]  # {task: TIR, percent}


@dataclass(frozen=True)
class Correlation:
    """Spearman's rho between TIR and the per-task gain, with the one-sided p-value for rho < 0."""

    rho: float | None  # None: undefined (a constant gain or TIR)
    p: float | None  # one-sided p-value (alternative: negative correlation); None with rho
    tasks: int  # tasks the correlation is computed over


def _number(text: str | None, path: Path, line: int, column: str, low: float, high: float) -> float:
    try:
        value = float((text or "").strip())
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or not low <= value <= high:
        raise InvalidInputError(
            f"{path}: row {line}, column {column}: expected a number from {low:g} to {high:g} (percent), "
            f"got {text!r}"
        )
    return value


def _text(text: str | None, path: Path, line: int, column: str) -> str:
    value = (text or "").strip()
    if not value:
        raise InvalidInputError(f"{path}: row {line}, column {column}: empty (expected a name)")
    return value


def read_results_csv(path: str | Path) -> PerTaskResults:
    """Read and validate a ``task, method, success_rate, tir`` CSV (rows are the file's lines, header: 1).

    Raises:
        InvalidInputError: An unreadable file, missing columns, an empty name, a non-numeric or
            out-of-range value, a task whose TIR differs between rows, a repeated task and method, or a
            task without a row for some method; each naming the file, row and column.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # -sig: a spreadsheet's byte-order mark
    except FileNotFoundError:
        raise InvalidInputError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidInputError(f"{path}: cannot read the file: {exc}") from None
    reader = csv.DictReader(text.splitlines())
    header = [name.strip() for name in reader.fieldnames or []]
    missing = [name for name in COLUMNS if name not in header]
    if missing:
        raise InvalidInputError(
            f"{path}: row 1 (header): missing column(s) {', '.join(missing)}; expected {','.join(COLUMNS)}"
        )
    reader.fieldnames = header
    rates: dict[str, dict[str, float]] = {}
    tir: dict[str, tuple[float, int]] = {}
    first_row: dict[tuple[str, str], int] = {}
    for record in reader:
        line = reader.line_num  # the file's line (blank lines are skipped, but counted)
        task = _text(record.get("task"), path, line, "task")
        method = _text(record.get("method"), path, line, "method")
        rate = _number(record.get("success_rate"), path, line, "success_rate", 0, 100)
        task_tir = _number(record.get("tir"), path, line, "tir", 0, 100)
        if (task, method) in first_row:
            raise InvalidInputError(
                f"{path}: row {line}: a second row for task {task!r} and method {method!r} "
                f"(first on row {first_row[task, method]})"
            )
        first_row[task, method] = line
        if task in tir and tir[task][0] != task_tir:
            value, where = tir[task]
            raise InvalidInputError(
                f"{path}: row {line}, column tir: task {task!r} has TIR {task_tir:g} here but {value:g} on "
                f"row {where} (one TIR per task)"
            )
        tir.setdefault(task, (task_tir, line))
        rates.setdefault(method, {})[task] = rate
    if not rates:
        raise InvalidInputError(f"{path}: no data rows (expected one row per task and method)")
    tasks = tuple(tir)
    for method, by_task in rates.items():
        absent = [task for task in tasks if task not in by_task]
        if absent:
            raise InvalidInputError(
                f"{path}: column method: method {method!r} has no row for task(s) {', '.join(absent)} "
                "(every method needs every task)"
            )
    return PerTaskResults(str(path), tasks, tuple(rates), rates, {task: v for task, (v, _) in tir.items()})


def spearman_negative(x: Sequence[float], y: Sequence[float]) -> Correlation:
    """Spearman's rho of ``x`` and ``y`` with the one-sided p-value for a negative correlation.

    Same as ``scipy.stats.spearmanr(x, y, alternative="less")``; an undefined rho (constant input) is None.
    """
    from scipy import stats

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConstantInputWarning: reported as rho None
        result = stats.spearmanr(x, y, alternative="less")
    rho, p = float(result.statistic), float(result.pvalue)
    if not math.isfinite(rho):
        return Correlation(None, None, len(x))
    return Correlation(rho, p, len(x))


def tir_correlations(results: PerTaskResults, method: str) -> dict[str, Correlation]:
    """TIR against the gain of ``method`` over each other method, then over the per-task strongest one.

    Args:
        results: The per-task rates (see :func:`read_results_csv`).
        method: The method whose gains are tested (e.g. ``seetraceact``).

    Returns:
        ``{other method: Correlation, ..., "strongest": Correlation}`` in the CSV's method order.

    Raises:
        InvalidInputError: ``method`` not in the CSV, no other method, a method named ``strongest``, or
            fewer than :data:`MIN_TASKS` tasks.
    """
    where = f"{results.source}: column method"
    if method not in results.rates:
        hint = did_you_mean(method, results.methods)
        raise InvalidInputError(
            f"{where}: no rows for method {method!r}{hint}; methods: {', '.join(results.methods)}"
        )
    others = [m for m in results.methods if m != method]
    if not others:
        raise InvalidInputError(f"{where}: only method {method!r}; need at least one other to compare with")
    if STRONGEST in others:
        raise InvalidInputError(
            f"{where}: a method may not be named {STRONGEST!r} (it names the comparison "
            "with the per-task strongest method); rename it"
        )
    if len(results.tasks) < MIN_TASKS:
        raise InvalidInputError(
            f"{results.source}: column task: {len(results.tasks)} task(s); a rank correlation needs at least "
            f"{MIN_TASKS}"
        )
    ours = results.rates[method]
    tir = [results.tir[task] for task in results.tasks]

    def gains(baseline: dict[str, float]) -> list[float]:
        return [round(ours[task] - baseline[task], GAIN_DECIMALS) for task in results.tasks]

    correlations = {m: spearman_negative(tir, gains(results.rates[m])) for m in others}
    strongest = {task: max(results.rates[m][task] for m in others) for task in results.tasks}
    correlations[STRONGEST] = spearman_negative(tir, gains(strongest))
    return correlations


def correlations_json(correlations: dict[str, Correlation]) -> dict[str, dict[str, float | None]]:
    """``{"<method>": {"rho": R, "p": P}, ..., "strongest": {...}}`` (None for an undefined rho)."""
    return {name: {"rho": c.rho, "p": c.p} for name, c in correlations.items()}


def format_correlations(results: PerTaskResults, method: str, correlations: dict[str, Correlation]) -> str:
    """A readable table of :func:`tir_correlations`."""
    width = max(len(name) for name in [*correlations, "compared with"])
    lines = [
        f"TIR vs per-task gain of {method} ({len(results.tasks)} tasks, {results.source}): Spearman's rho, "
        "one-sided p for rho < 0",
        f"{'compared with':{width}s}  {'rho':>7s}  {'p':>9s}",
    ]
    for name, c in correlations.items():
        rho = "n/a" if c.rho is None else f"{c.rho:+.3f}"
        p = "n/a" if c.p is None else f"{c.p:.2e}"
        note = "  (per task, the best of the others)" if name == STRONGEST else ""
        lines.append(f"{name:{width}s}  {rho:>7s}  {p:>9s}{note}")
    return "\n".join(lines) + "\n"
