"""The per-task plot's legend: every method keeps its entry; one without an evaluation says so."""

from __future__ import annotations

from pathlib import Path

from results_helpers import LABELS, MAIN_RESULTS, main_experiment

from framework.results.collect import collect_results
from framework.results.plots import per_task_figure
from framework.results.tables import build_table


def test_a_method_without_an_evaluation_keeps_its_legend_entry_marked_not_evaluated(tmp_path: Path) -> None:
    table = build_table(collect_results(main_experiment(tmp_path)), None)
    figure = per_task_figure(table)
    legends = {ax.get_title(): [t.get_text() for t in ax.get_legend().get_texts()] for ax in figure.axes}
    expected = {}  # from the hand-written results: a (split, demos) setting without a method's summary
    for split in ("category_balanced", "precision_sensitive"):
        for demos in ("same", "cross"):
            entries = []
            for method in ("vid2robot", "seetraceact"):
                evaluated = (method, split, demos) in MAIN_RESULTS
                entries.append(LABELS[method] + ("" if evaluated else " (not evaluated)"))
            expected[f"{LABELS[split]} / {LABELS[demos]}"] = entries
    assert legends == expected
    assert legends["Category-balanced / Cross-emb demo"][0] == "Vid2Robot (not evaluated)"


def test_every_bar_is_labelled_with_its_count(tmp_path: Path) -> None:
    """A 0-of-10 bar has no height; its label still says what was measured (from the hand-written results)."""
    table = build_table(collect_results(main_experiment(tmp_path)), None)
    figure = per_task_figure(table)
    labels = {ax.get_title(): sorted(t.get_text() for t in ax.texts) for ax in figure.axes}
    for split in ("category_balanced", "precision_sensitive"):
        for demos in ("same", "cross"):
            counts = [
                f"{k}/{n}"
                for method in ("vid2robot", "seetraceact")
                for k, n in MAIN_RESULTS.get((method, split, demos), ({}, True))[0].values()
            ]
            assert labels[f"{LABELS[split]} / {LABELS[demos]}"] == sorted(counts)
    assert "0/10" in labels["Precision-sensitive / Cross-emb demo"]
