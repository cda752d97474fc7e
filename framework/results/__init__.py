"""Results of evaluated runs: the paper's tables (``dcvla table``) and the TIR analysis (``dcvla analyze``).

Modules, one job each: :mod:`~framework.results.summary` (reading a run's ``eval/summary.json``),
:mod:`~framework.results.collect` (the runs of an experiment file or a runs directory),
:mod:`~framework.results.tables` (cells of the three table shapes), :mod:`~framework.results.render`
(markdown, LaTeX, CSV), :mod:`~framework.results.plots` (per-task bars, TIR against gain),
:mod:`~framework.results.tir_analysis` (Spearman's rho of TIR and per-task gain) and
:mod:`~framework.results.cli` (the two commands). Wilson intervals come from
:mod:`~framework.evaluation.stats`.
"""

FORMATS = ("md", "latex", "csv")  # `dcvla table --format` choices (kept here: the CLI imports nothing)
