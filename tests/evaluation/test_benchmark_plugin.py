"""A third benchmark registered from the tests (``tests/evaluation/toy_benchmark.py``): ``dcvla train`` makes
its data through it and ``dcvla eval`` rolls a trained policy out in its environment, with no change to
either command.

The toy benchmark ("toy_reach") is a synthetic LeRobot dataset (``framework.data.synthetic``) plus a
simulator-free environment whose verdict depends on the action it receives: an episode succeeds at its
first step when the policy's first action component is positive, else it times out after ``MAX_STEPS``.
The environment logs what it received, so the test checks the evaluation records against the
environment's own account, not against the evaluation code.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

from tests.evaluation.toy_benchmark import MAX_STEPS, SEEDS


def test_a_benchmark_registered_from_a_test_module_trains_and_evaluates_through_the_cli(
    tmp_path: Path, capsys: Any
) -> None:
    from framework.cli import main

    assert main(["benchmark", "info", "toy_reach", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["eval_seeds"] == list(SEEDS)
    experiment = {
        "name": "toy",
        "output_dir": str(tmp_path / "outputs"),
        "backbone": {"type": "gr00t_n15", "size": "tiny", "tune_llm": True},
        "method": {"type": "no_demo"},
        "data": {"benchmark": {"type": "toy_reach"}, "num_workers": 0},
        "train": {"steps": 2, "batch_size": 2, "warmup_steps": 0, "log_every": 1, "device": "cpu"},
        "eval": {"device": "cpu", "workers": 2, "executed_steps": 2},
    }
    path = tmp_path / "toy.yaml"
    path.write_text(yaml.safe_dump(experiment, sort_keys=False))
    run = tmp_path / "run"
    assert main(["train", str(path), "--out", str(run), "--no-progress"]) == 0
    root = tmp_path / "outputs" / "datasets" / "toy_reach"
    assert (root / "robot" / "meta" / "info.json").is_file()  # the benchmark made its data
    assert main(["eval", str(run), "--no-progress"]) == 0
    records = [json.loads(line) for line in (run / "eval" / "episodes.jsonl").read_text().splitlines()]
    logged = {e["seed"]: e for e in map(json.loads, (root / "env_log.jsonl").read_text().splitlines())}
    assert sorted(r["seed"] for r in records) == sorted(logged) == list(SEEDS)
    for record in records:  # the records are the environment's verdicts on the actions it received
        truth = logged[record["seed"]]
        assert record["success"] == truth["success"] == (truth["a0"] > 0)
        assert record["steps"] == (1 if truth["success"] else MAX_STEPS)
        assert record["failure"] == (None if truth["success"] else "timeout")
    summary = json.loads((run / "eval" / "summary.json").read_text())
    assert summary["episodes"] == len(SEEDS)
    assert summary["successes"] == sum(e["success"] for e in logged.values())

    # the closed-loop demo-use probe: the same episodes with swapped demos, into their own folder; a policy
    # without a demo (same noise seeds) does exactly what it did with the right ones
    assert main(["eval", str(run), "--swapped-demos", "--no-progress"]) == 0
    swapped = json.loads((run / "eval_swapped_demos" / "summary.json").read_text())
    assert swapped["settings"]["swapped_demos"] is True and "swapped_demos" not in summary["settings"]
    assert json.loads((run / "eval" / "summary.json").read_text()) == summary  # the tables' eval is untouched
    capsys.readouterr()
    assert main(["analyze", "demo-use", str(run), "--episodes", "2", "--json"]) == 0
    (use,) = json.loads(capsys.readouterr().out)
    loop = use["closed_loop"]
    assert loop["right"]["episodes"] == loop["swapped"]["episodes"] == len(SEEDS)
    assert loop["right"]["successes"] == summary["successes"] == loop["swapped"]["successes"]
    assert loop["difference"] == 0.0


def test_a_run_saved_with_the_old_tabletop_key_is_the_same_finished_run(
    no_demo_run: Path, tmp_path: Path
) -> None:
    """A run directory written before benchmarks were plugins (``data.tabletop`` in its config.yaml) is
    found finished by the same experiment in today's form, not refused as a different config."""
    from framework.config.loader import load_experiment
    from framework.training.loop import train
    from tests.evaluation.conftest import copy_run

    old = copy_run(no_demo_run, tmp_path / "old_run")
    saved = yaml.safe_load((old / "config.yaml").read_text())
    benchmark = saved["data"].pop("benchmark")
    assert benchmark.pop("type") == "tabletop"
    saved["data"]["tabletop"] = benchmark
    (old / "config.yaml").write_text(yaml.safe_dump(saved, sort_keys=False))
    (run,) = load_experiment(no_demo_run.parent / f"{no_demo_run.name}.yaml")
    result = train(run, old, resume=True, progress=False)
    assert result.step == 2 and result.run_dir == old
