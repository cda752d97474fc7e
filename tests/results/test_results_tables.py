"""The three table shapes (and the flat list) from hand-written summaries of a grid experiment file."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest
from results_helpers import LABELS, MISSING, PARTIAL, main_experiment, run_dir, write_grid, write_summary

from framework.config.loader import load_experiment
from framework.core.errors import InvalidInputError
from framework.evaluation.stats import wilson_interval
from framework.results.collect import collect_results
from framework.results.render import render_table
from framework.results.tables import AVERAGE, SUCCESS, build_table
from framework.rundir.layout import write_run_files


def column(split: str, demos: str) -> str:
    return f"split={split},demos={demos}"


def test_load_experiment_accepts_the_grid(tmp_path: Path) -> None:
    runs = load_experiment(main_experiment(tmp_path))
    assert len(runs) == 8 and runs[0].labels == {
        "method": "vid2robot",
        "split": "category_balanced",
        "demos": "same",
    }
    assert runs[0].config.table is not None and runs[0].config.table.kind == "main"


def test_main_cells(tmp_path: Path) -> None:
    table = build_table(collect_results(main_experiment(tmp_path)))
    assert [r.key for r in table.rows] == ["vid2robot", "seetraceact"]
    assert [r.title for r in table.rows] == ["Vid2Robot", "SeeTraceAct (Ours)"]
    assert table.rows[1].ours and table.rows[1].rule_before and table.ours == "seetraceact"
    assert [c.levels for c in table.columns] == [
        ("Category-balanced", "Same-emb demo"),
        ("Category-balanced", "Cross-emb demo"),
        ("Precision-sensitive", "Same-emb demo"),
        ("Precision-sensitive", "Cross-emb demo"),
    ]
    cell = table.cells["seetraceact", column("category_balanced", "same")]
    assert (cell.successes, cell.episodes, cell.rate) == (9, 20, 0.45)
    assert cell.interval == wilson_interval(9, 20)
    assert table.cells["vid2robot", column("category_balanced", "cross")].empty
    assert table.cells["vid2robot", column("precision_sensitive", "same")].incomplete
    assert table.best == {
        ("seetraceact", column("category_balanced", "same")),
        ("seetraceact", column("category_balanced", "cross")),  # the only evaluated cell of its column
        ("vid2robot", column("precision_sensitive", "same")),  # a partial best keeps its dagger
        # precision_sensitive / cross: a 2/20 tie, neither marked
    }
    assert table.missing == (MISSING,) and table.partial == (PARTIAL,)
    assert table.panels[0].title == "Category-balanced / Same-emb demo"
    assert table.panels[2].tasks == ("pick_block", "press_button")


def test_main_markdown(tmp_path: Path) -> None:
    text = render_table(build_table(collect_results(main_experiment(tmp_path))), "md")
    lines = text.splitlines()
    assert lines[0] == "**Unseen tasks**"
    assert lines[2] == (
        "| Method | Category-balanced / Same-emb demo | Category-balanced / Cross-emb demo | "
        "Precision-sensitive / Same-emb demo | Precision-sensitive / Cross-emb demo |"
    )
    assert lines[3] == "|:---|:---:|:---:|:---:|:---:|"
    assert lines[4] == (
        "| Vid2Robot | 30.0% [14.5, 51.9] n=20 | — | **50.0%**† [29.9, 70.1] n=20 | 10.0% [2.8, 30.1] n=20 |"
    )
    assert lines[5].startswith(
        "| SeeTraceAct (Ours) | **45.0%** [25.8, 65.8] n=20 | **30.0%** [14.5, 51.9] n=20 |"
    )
    assert f"Partial evaluations (complete: false): {PARTIAL}" in text
    assert f"Missing evaluations (— where a cell has none): {MISSING}" in text
    assert "† incomplete" in text


def test_main_latex(tmp_path: Path) -> None:
    text = render_table(build_table(collect_results(main_experiment(tmp_path))), "latex")
    assert "\\begin{tabular}{lcccc}" in text and "\\toprule" in text and "\\bottomrule" in text
    assert "& \\multicolumn{2}{c}{Category-balanced} & \\multicolumn{2}{c}{Precision-sensitive} \\\\" in text
    assert "\\cmidrule(lr){2-3} \\cmidrule(lr){4-5}" in text
    assert "Method & Same-emb demo & Cross-emb demo & Same-emb demo & Cross-emb demo \\\\" in text
    assert "Vid2Robot & 30.0\\% {\\scriptsize[14.5, 51.9], n=20} & --- & \\textbf{50.0\\%}$^\\dagger$" in text
    assert "\\midrule\n      SeeTraceAct (Ours) & \\textbf{45.0\\%} {\\scriptsize[25.8, 65.8], n=20}" in text
    assert "\\caption{Unseen tasks}" in text
    assert "tbl/method=vid2robot,split=category\\_balanced,demos=cross" in text  # escaped run name


def test_main_csv(tmp_path: Path) -> None:
    text = render_table(build_table(collect_results(main_experiment(tmp_path))), "csv")
    rows = list(csv.DictReader(io.StringIO(text)))
    assert list(rows[0]) == [
        "row",
        "column",
        "successes",
        "episodes",
        "success_rate",
        "ci_low",
        "ci_high",
        "best",
        "partial",
    ]
    assert len(rows) == 8
    by_key = {(r["row"], r["column"]): r for r in rows}
    r = by_key["seetraceact", column("category_balanced", "same")]
    low, high = wilson_interval(9, 20)
    assert (r["successes"], r["episodes"], float(r["success_rate"]), r["best"], r["partial"]) == (
        "9",
        "20",
        45.0,
        "1",
        "0",
    )
    assert float(r["ci_low"]) == pytest.approx(100 * low) and float(r["ci_high"]) == pytest.approx(100 * high)
    assert by_key["vid2robot", column("category_balanced", "cross")]["success_rate"] == ""
    assert by_key["vid2robot", column("precision_sensitive", "same")]["partial"] == "1"


ABLATION_GRID = {
    "row": {"description": ["no_demo", "no_trace", "full"]},
    "split": {"data.benchmark.split": ["category_balanced", "precision_sensitive"]},
}


def ablation_experiment(tmp_path: Path, table: dict) -> Path:
    path = write_grid(tmp_path, ABLATION_GRID, table, name="abl")
    counts = {"no_demo": ((3, 20), (1, 20)), "no_trace": ((4, 20), (2, 20)), "full": ((6, 20), (4, 20))}
    for row, (cb, ps) in counts.items():
        write_summary(run_dir(tmp_path, "abl", f"row={row},split=category_balanced"), {"pick_cup": cb})
        write_summary(run_dir(tmp_path, "abl", f"row={row},split=precision_sensitive"), {"pick_block": ps})
    return path


def test_ablation(tmp_path: Path) -> None:
    labels = {"no_demo": "GR00T N1.5 backbone (no demonstrations)", "full": "\\textsc{SeeTraceAct} (Ours)"}
    spec = {"kind": "ablation", "rows": "row", "average": ["split"], "labels": labels, "ours": "full"}
    table = build_table(collect_results(ablation_experiment(tmp_path, spec)))
    assert [c.levels for c in table.columns] == [("Success rate",)]
    cell = table.cells["full", SUCCESS]
    assert (cell.successes, cell.episodes) == (10, 40) and cell.interval == wilson_interval(10, 40)
    assert table.best == {("full", SUCCESS)}
    md = render_table(table, "md")
    assert md.startswith("| Method | Success rate |\n")
    assert "| GR00T N1.5 backbone (no demonstrations) | 10.0% [" in md and "| **25.0%** [" in md
    latex = render_table(table, "latex")
    assert "\\textsc{SeeTraceAct} (Ours) & \\textbf{25.0\\%}" in latex  # a label with a backslash is LaTeX
    assert "no\\_trace & 15.0\\%" in latex
    assert table.panels[0].tasks == ("pick_cup", "pick_block")


def test_an_unnamed_axis_is_an_error(tmp_path: Path) -> None:
    path = ablation_experiment(tmp_path, {"kind": "ablation", "rows": "row"})
    with pytest.raises(InvalidInputError, match=r"table.average: grid axis 'split' has 2 labels"):
        build_table(collect_results(path))


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        (
            {"kind": "ablation", "rows": "rows", "average": ["split"]},
            r"table.rows: 'rows' is not a grid axis \(did you mean 'row'\?\); grid axes: row, split",
        ),
        (
            {"kind": "ablation", "rows": "row", "average": ["row", "split"]},
            r"table.average: axis 'row' is already named by table.rows",
        ),
        (
            {"kind": "ablation", "rows": "row", "columns": ["split"]},
            r"table.columns: only kind main has column axes",
        ),
    ],
)
def test_bad_table_blocks(tmp_path: Path, spec: dict, message: str) -> None:
    path = ablation_experiment(tmp_path, spec)
    with pytest.raises(InvalidInputError, match=message) as info:
        build_table(collect_results(path))
    assert str(info.value).startswith(str(path))


PER_TASK_GRID = {"method": {"description": ["vid2robot", "uniskill", "seetraceact"]}}
PER_TASK = {
    "vid2robot": {"pick_cup": (6, 10), "press_button": (2, 10), "push_can": (5, 10), "mystery": (1, 10)},
    "uniskill": {"pick_cup": (4, 10), "press_button": (3, 10), "push_can": (7, 10), "mystery": (2, 10)},
    "seetraceact": {"pick_cup": (8, 10), "press_button": (6, 10), "push_can": (6, 10), "mystery": (2, 10)},
}
TIR = {"pick_cup": 0.7227, "press_button": 0.8752, "push_can": 2.8455}


def per_task_experiment(tmp_path: Path, complete: bool = True) -> Path:
    spec = {"kind": "per_task", "rows": "method", "labels": LABELS, "ours": "seetraceact"}
    path = write_grid(tmp_path, PER_TASK_GRID, spec, name="all")
    for method, tasks in PER_TASK.items():
        write_summary(run_dir(tmp_path, "all", f"method={method}"), tasks, complete or method != "uniskill")
    return path


def test_per_task(tmp_path: Path) -> None:
    table = build_table(collect_results(per_task_experiment(tmp_path)), TIR)
    assert [r.key for r in table.rows] == ["pick_cup", "press_button", "push_can", "mystery", AVERAGE]
    assert [c.key for c in table.columns] == ["vid2robot", "uniskill", "seetraceact"]
    assert table.tir is not None and table.tir["mystery"] is None
    assert table.tir[AVERAGE] == pytest.approx(sum(TIR.values()) / 3)
    average = table.cells[AVERAGE, "seetraceact"]
    assert (average.successes, average.episodes) == (22, 40)  # pooled = task mean (10 episodes each)
    assert table.best == {  # per row: the best method on each task
        ("pick_cup", "seetraceact"),
        ("press_button", "seetraceact"),
        ("push_can", "uniskill"),
        # mystery: uniskill and seetraceact tie at the top, neither is marked
        (AVERAGE, "seetraceact"),
    }
    md = render_table(table, "md").splitlines()
    assert md[0] == "| Task | Vid2Robot | UniSkill | SeeTraceAct (Ours) | TIR (%) |"
    assert (
        md[2]
        == "| pick_cup | 60.0% [31.3, 83.2] n=10 | 40.0% [16.8, 68.7] n=10 | **80.0%** [49.0, 94.3] n=10 "
        "| 0.723 |"
    )
    assert md[5].endswith("| — |") and md[6].startswith("| **Average** | 35.0% [")
    latex = render_table(table, "latex")
    assert "Task & Vid2Robot & UniSkill & SeeTraceAct (Ours) & TIR (\\%) \\\\" in latex
    assert "\\midrule\n      Average &" in latex and "pick\\_cup &" in latex
    results = collect_results(per_task_experiment(tmp_path))
    assert build_table(results).tir is None and build_table(results, {"other_task": 1.0}).tir is None
    assert "TIR" not in render_table(build_table(results), "md")


def test_per_task_csv_feeds_the_analysis(tmp_path: Path) -> None:
    from scipy import stats

    from framework.results.tir_analysis import read_results_csv, tir_correlations

    table = build_table(collect_results(per_task_experiment(tmp_path)), TIR)
    text = render_table(table, "csv")
    rows = list(csv.DictReader(io.StringIO(text)))
    assert text.startswith("task,method,success_rate,tir\n") and len(rows) == 12  # no Average row
    assert rows[0] == {"task": "pick_cup", "method": "vid2robot", "success_rate": "60", "tir": "0.7227"}
    assert rows[9]["task"] == "mystery" and rows[9]["tir"] == ""
    known = "\n".join(line for line in text.splitlines() if not line.startswith("mystery,"))  # no TIR
    path = tmp_path / "per_task.csv"
    path.write_text(known + "\n")
    c = tir_correlations(read_results_csv(path), "seetraceact")
    tir = list(TIR.values())
    ours = [80.0, 60.0, 60.0]
    expected = stats.spearmanr(
        tir, [o - b for o, b in zip(ours, [60.0, 30.0, 70.0], strict=True)], alternative="less"
    )
    assert c["strongest"].rho == pytest.approx(expected.statistic)
    assert c["strongest"].p == pytest.approx(expected.pvalue)


def test_per_task_partial(tmp_path: Path) -> None:
    table = build_table(collect_results(per_task_experiment(tmp_path, complete=False)), TIR)
    assert table.partial == ("all/method=uniskill",)
    assert ("push_can", "uniskill") in table.best  # the best keeps its dagger
    assert "**70.0%**† [" in render_table(table, "md")


def runs_directory(tmp_path: Path, experiment: Path, skip: str | None = None) -> Path:
    """Turn the experiment's run dirs into real ones (config.yaml + run.json), as training writes them."""
    for run in load_experiment(experiment):
        if skip and skip in run.name:
            continue
        write_run_files(Path(run.config.output_dir) / run.name, run, "dcvla train ...")
    return tmp_path / "outputs"


def test_runs_directory_matches_the_file(tmp_path: Path) -> None:
    experiment = main_experiment(tmp_path)
    root = runs_directory(tmp_path, experiment)
    from_file = build_table(collect_results(experiment))
    from_dir = build_table(collect_results(root))
    assert from_dir.cells == from_file.cells and from_dir.best == from_file.best
    # no grid order in a folder: rows follow the order of table.labels (seetraceact after vid2robot)
    assert [r.key for r in from_dir.rows] == ["vid2robot", "seetraceact"]
    assert [c.key for c in from_dir.columns] == [c.key for c in from_file.columns]


def test_runs_directory_without_a_run(tmp_path: Path) -> None:
    experiment = main_experiment(tmp_path)
    root = runs_directory(tmp_path, experiment, skip="vid2robot,split=category_balanced,demos=cross")
    table = build_table(collect_results(root))
    assert table.missing == ("no run with method=vid2robot,split=category_balanced,demos=cross",)


def test_flat_list(tmp_path: Path) -> None:
    path = write_grid(tmp_path, {"seed": {"train.seed": [0, 1]}}, None, name="flat")
    write_summary(run_dir(tmp_path, "flat", "seed=0"), {"pick_cup": (3, 10)})
    table = build_table(collect_results(path))
    assert table.kind == "flat" and [r.key for r in table.rows] == ["flat/seed=0", "flat/seed=1"]
    assert table.best == {("flat/seed=0", SUCCESS)} and table.missing == ("flat/seed=1",)
    md = render_table(table, "md")
    assert "| flat/seed=0 | **30.0%** [10.8, 60.3] n=10 |" in md and "| flat/seed=1 | — |" in md
    from_dir = build_table(collect_results(runs_directory(tmp_path, path)))
    assert from_dir.kind == "flat" and from_dir.cells == table.cells


def test_no_runs_in_a_folder(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match="no run directories found"):
        collect_results(tmp_path)
    with pytest.raises(InvalidInputError, match="no such file or directory"):
        collect_results(tmp_path / "missing.yaml")


def _seen_unseen_grid(tmp_path: Path) -> Path:
    """Two methods, each evaluated on held-out seeds of a training task and on an unseen task."""
    path = write_grid(
        tmp_path,
        {"method": {"description": ["vid2robot", "seetraceact"]}},
        {"kind": "main", "rows": "method", "labels": LABELS},
        name="su",
    )
    counts = {"vid2robot": ((7, 10), (1, 10)), "seetraceact": ((9, 10), (3, 10))}
    for method, (seen, unseen) in counts.items():
        tasks = {"pick_coke": seen, "pick_cup": unseen}
        write_summary(run_dir(tmp_path, "su", f"method={method}"), tasks, splits={"pick_coke": "seen"})
    return path


def test_seen_and_unseen_tasks_get_columns_side_by_side(tmp_path: Path) -> None:
    table = build_table(collect_results(_seen_unseen_grid(tmp_path)))
    assert [c.key for c in table.columns] == ["split=seen", "split=unseen"]
    assert [c.levels for c in table.columns] == [("Seen tasks",), ("Unseen tasks",)]
    seen, unseen = table.cells["seetraceact", "split=seen"], table.cells["seetraceact", "split=unseen"]
    assert (seen.successes, seen.episodes, unseen.successes, unseen.episodes) == (9, 10, 3, 10)
    assert seen.interval == wilson_interval(9, 10)  # pooled over the split's tasks only
    md = render_table(table, "md")
    assert "Seen tasks" in md and "Unseen tasks" in md and "**90.0%** [59.6, 98.2] n=10" in md


def test_a_cell_filled_from_other_demos_is_refused(tmp_path: Path) -> None:
    path = main_experiment(tmp_path)  # every run's summary says the demos its cell claims
    build_table(collect_results(path))
    wrong = run_dir(tmp_path, "tbl", "method=seetraceact,split=category_balanced,demos=same")
    write_summary(wrong, {"pick_cup": (5, 10), "push_can": (4, 10)}, demos="cross")
    with pytest.raises(InvalidInputError, match=r"asks for 'same' demos .* evaluated with 'cross'"):
        build_table(collect_results(path))


def test_a_row_evaluated_at_different_checkpoints_is_flagged(tmp_path: Path) -> None:
    path = main_experiment(tmp_path)
    assert not build_table(collect_results(path)).notes
    late = run_dir(tmp_path, "tbl", "method=seetraceact,split=category_balanced,demos=cross")
    write_summary(late, {"pick_cup": (3, 10), "push_can": (3, 10)}, checkpoint_step=300)
    (note,) = build_table(collect_results(path)).notes
    assert note.startswith("‡ SeeTraceAct (Ours): its runs were evaluated with different checkpoint_step")
    assert "300: tbl/method=seetraceact,split=category_balanced,demos=cross" in note
    assert note in render_table(build_table(collect_results(path)), "md")
