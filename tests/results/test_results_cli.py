"""`dcvla table` and `dcvla analyze tir` through framework.cli.main: outputs, plots, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from results_helpers import LABELS, main_experiment, run_dir, write_grid, write_summary

from framework.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


def per_task_experiment(tmp_path: Path) -> Path:
    spec = {
        "kind": "per_task",
        "rows": "method",
        "labels": LABELS,
        "ours": "seetraceact",
        "title": "All tasks",
    }
    path = write_grid(
        tmp_path, {"method": {"description": ["vid2robot", "uniskill", "seetraceact"]}}, spec, "all"
    )
    counts = {
        "vid2robot": [6, 2, 5, 3],
        "uniskill": [4, 3, 7, 3],
        "seetraceact": [8, 6, 6, 2],
    }
    tasks = ["pick_cup", "press_button", "push_can", "close_laptop"]  # tabletop tasks: TIR from tir.json
    for method, successes in counts.items():
        summary = {task: (s, 10) for task, s in zip(tasks, successes, strict=True)}
        write_summary(run_dir(tmp_path, "all", f"method={method}"), summary)
    return path


def no_temporary_files(folder: Path) -> bool:
    return not [p for p in folder.rglob(".*") if p.name.endswith((".tmp", ".tmp.png"))]


def test_table_to_stdout_writes_plots_into_the_experiment_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["table", str(main_experiment(tmp_path))]) == 0
    out, err = capsys.readouterr()
    assert out.startswith("**Unseen tasks**\n\n| Method |") and "Missing evaluations" in out
    root = tmp_path / "outputs" / "tbl"
    for name in ("table_per_task.png", "table_tir_gain.png"):
        assert (root / name).read_bytes().startswith(PNG)
        assert f"plot: {root / name}" in err
    assert no_temporary_files(root)


@pytest.mark.parametrize("fmt", ["md", "latex", "csv"])
def test_table_out(tmp_path: Path, capsys: pytest.CaptureFixture[str], fmt: str) -> None:
    out = tmp_path / "results" / f"main.{fmt}"
    assert main(["table", str(main_experiment(tmp_path)), "--format", fmt, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out}" in printed
    text = out.read_text()
    start = {"md": "**Unseen tasks**", "latex": "\\begin{table}[t]", "csv": "row,column,successes"}[fmt]
    assert text.startswith(start)
    if fmt == "csv":
        assert "Missing evaluations" in printed and "Missing" not in text  # notes go to the terminal
    assert (out.parent / "main_per_task.png").read_bytes().startswith(PNG)
    assert (out.parent / "main_tir_gain.png").read_bytes().startswith(PNG)
    assert no_temporary_files(out.parent)


def test_no_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "t.md"
    assert main(["table", str(main_experiment(tmp_path)), "--out", str(out), "--no-plots"]) == 0
    assert "plot:" not in capsys.readouterr().out and not list(tmp_path.glob("t_*.png"))


def test_per_task_csv_into_analyze(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from framework.benchmarks.tabletop.tir import load_tir

    csv_path = tmp_path / "table3.csv"
    assert main(["table", str(per_task_experiment(tmp_path)), "--format", "csv", "--out", str(csv_path)]) == 0
    capsys.readouterr()
    lines = csv_path.read_text().splitlines()
    assert lines[0] == "task,method,success_rate,tir" and len(lines) == 13
    assert lines[1] == f"pick_cup,vid2robot,60,{100 * load_tir()['pick_cup']:.10g}"
    assert (tmp_path / "table3_tir_gain.png").read_bytes().startswith(PNG)
    assert main(["analyze", "tir", str(csv_path), "--method", "seetraceact", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert list(result) == ["vid2robot", "uniskill", "strongest"]
    assert all(-1 <= v["rho"] <= 1 and 0 <= v["p"] <= 1 for v in result.values())


def test_table_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    experiment = main_experiment(tmp_path)
    bad = (
        run_dir(tmp_path, "tbl", "method=vid2robot,split=category_balanced,demos=same")
        / "eval"
        / "summary.json"
    )
    bad.write_text("{not json")
    assert main(["table", str(experiment)]) == 2
    assert f"error: {bad}: not valid JSON (line 1, column 2)" in capsys.readouterr().err
    assert main(["table", str(tmp_path / "empty_folder_that_is_missing")]) == 2
    assert "no such file or directory" in capsys.readouterr().err
