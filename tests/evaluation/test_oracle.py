"""The oracle check of the action path: the scripted expert's actions, served through everything a trained
policy goes through (normalizer, chunking and executed steps, env worker processes, camera mapping, success
predicate), succeed exactly where the expert succeeds (:mod:`tests.evaluation.oracle`).

``ORACLE_TASKS=press_button,push_block`` restricts the default test to those tasks (debugging)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.evaluation.helpers import stand_in_policy, write_seed_benchmark
from tests.evaluation.oracle import ExpertOracle, expert_normalizer, record_experts, round_trip

CAMERAS = ("front", "side", "wrist")
IMAGE_SIZE = 32
EXECUTED = 8


def run_oracle(tmp_path: Path, tasks: dict[str, list[int]]) -> tuple[dict, list, ExpertOracle]:
    """Record the experts of ``tasks``' seeds, then evaluate the oracle on those seeds (2 env workers)."""
    from framework.benchmarks.tabletop.tasks import TASKS
    from framework.evaluation import evaluate

    raw = [
        e for task, task_seeds in tasks.items() for e in record_experts(task, task_seeds, (), IMAGE_SIZE)[1]
    ]
    normalizer = expert_normalizer(raw)  # min-max over the experts' data, as training computes it
    seeds, episodes = [], []
    for task, task_seeds in tasks.items():
        entries, recorded = record_experts(task, task_seeds, CAMERAS, IMAGE_SIZE, round_trip(normalizer))
        episodes += recorded
        seeds += [{"task": task, **entry} for entry in entries]
    evaluation = {"executed_steps": EXECUTED, "workers": 2}
    run = write_seed_benchmark(tmp_path / "bench", seeds, IMAGE_SIZE, CAMERAS, evaluation)
    oracle = ExpertOracle(episodes, {TASKS[t].instruction: t for t in tasks}, normalizer)
    states, actions = episodes[0].states.shape[1], episodes[0].actions.shape[1]
    policy = stand_in_policy(oracle, normalizer, CAMERAS, int(states), int(actions))
    summary = evaluate(run, progress=False, policy=policy)
    return summary, episodes, oracle


def check_oracle(summary: dict, episodes: list, oracle: ExpertOracle) -> None:
    records = {
        (r["task"], r["seed"]): r
        for r in map(
            json.loads, (Path(summary["run_dir"]) / "eval" / "episodes.jsonl").read_text().splitlines()
        )
    }
    assert len(records) == len(episodes)
    for episode in episodes:
        record = records[episode.task, episode.seed]
        assert record["failure"] in (None, "timeout"), record
        assert record["success"] == episode.success, (episode.task, episode.seed, record)
        if episode.success:  # it replayed the expert to the step: its length, chunk by chunk
            assert record["steps"] == len(episode.actions), (episode.task, episode.seed, record)
            asked = [t for task, seed, t in oracle.requests if (task, seed) == (episode.task, episode.seed)]
            assert asked == list(range(0, len(episode.actions), EXECUTED))
    assert sum(e.success for e in episodes) >= 0.8 * len(episodes)  # the experts solve these seeds


# every base task, seed 0, with two env worker processes (the default run; seeds 1-6 under -m slow). The
# demo-needed family tasks are left out: the oracle finds an episode's expert by its instruction, which a
# family shares (their experts are the base tasks' plans, checked by test_tabletop_experts.py).
EVERY_TASK = [
    "pick_coke",
    "stack_blocks",
    "stack_cups",
    "close_laptop",
    "pick_block",
    "pick_cup",
    "press_button",
    "stack_blocks_swapped",
    "press_blue_button",
    "push_block",
    "push_can",
    "place_block_on_plate",
]


def test_expert_oracle_succeeds_through_the_whole_action_path(tmp_path: Path) -> None:
    pytest.importorskip("robosuite")
    import os

    from framework.benchmarks.tabletop.tasks import BASE_TASKS

    assert sorted(EVERY_TASK) == sorted(BASE_TASKS)
    tasks = os.environ.get("ORACLE_TASKS", ",".join(EVERY_TASK)).split(",")
    summary, episodes, oracle = run_oracle(tmp_path, {task: [0] for task in tasks})
    check_oracle(summary, episodes, oracle)


@pytest.mark.slow
def test_expert_oracle_on_six_more_seeds_of_every_task(tmp_path: Path) -> None:
    pytest.importorskip("robosuite")
    summary, episodes, oracle = run_oracle(tmp_path, {task: list(range(1, 7)) for task in EVERY_TASK})
    check_oracle(summary, episodes, oracle)
    assert np.mean([e.success for e in episodes]) >= 0.9
