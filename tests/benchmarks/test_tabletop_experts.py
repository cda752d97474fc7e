"""Scripted experts: every task's Panda and GR1 (or substitute demonstrator) expert succeeds.

MuJoCo is bit-exact on one machine but not across CPU types (another instruction set rounds differently and
contacts amplify it), so no test here hinges on one seed: an expert passes if one of its first
``ATTEMPTS`` seeds succeeds (an expert at the 95 % target fails that with probability 0.05 ** ATTEMPTS), and
the same holds with the initial state perturbed by 1e-6, this machine's stand-in for another CPU. The
success rates themselves are measured by ``dcvla benchmark experts tabletop --seeds 20`` (the ``slow`` test
below runs it and checks every expert but the one named below the 95 % target keeps 17 of 20).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("robosuite")

from framework.benchmarks.tabletop.env import TabletopEnv
from framework.benchmarks.tabletop.expert_table import demonstrator, expert_table, measure_cell
from framework.benchmarks.tabletop.experts import make_expert, run_expert
from framework.benchmarks.tabletop.plans import make_plan
from framework.benchmarks.tabletop.tasks import TASKS

ATTEMPTS = 3  # seeds an expert may use to show one success
PERTURB = 1e-6  # initial-state perturbation standing in for another CPU's rounding
# below the 95 % target over 20 perturbed seeds (dcvla benchmark experts tabletop --seeds 20 --perturb 1e-6:
# 11/20), with why in the tabletop README, "Experts": the GR1's opening hand sweeps the top block off
BELOW_TARGET = {("stack_blocks", "gr1")}
# the slow check's floor: 17 of 20, so that one machine's unlucky seed or two at a 95 % expert does not fail
# it (P(<= 16 of 20 | p = 0.95) = 1.6 %); the table itself is the measurement
SLOW_FLOOR = 0.85


def test_every_task_has_a_plan():
    env = TabletopEnv("pick_block", cameras=())
    env.reset(seed=0)
    for task in TASKS:
        if set(TASKS[task].objects) == set(env.spec_task.objects):
            assert make_plan(task, env.scene)
    env.close()


def _succeeds(task: str, robot: str, perturb: float) -> None:
    env = TabletopEnv(task, robot=robot, cameras=())
    results = []
    for seed in range(ATTEMPTS):
        results.append(run_expert(env, seed, perturb=perturb))
        if results[-1]["success"]:
            break
    env.close()
    assert results[-1]["success"], (task, robot, perturb, results)
    assert results[-1]["steps"] <= TASKS[task].max_steps


@pytest.mark.parametrize(
    "perturb", [0.0, pytest.param(PERTURB, marks=pytest.mark.slow)], ids=["exact", "perturbed"]
)
@pytest.mark.parametrize("task", sorted(TASKS))
def test_panda_expert_succeeds(task, perturb):
    _succeeds(task, "panda", perturb)


@pytest.mark.parametrize(
    "perturb", [0.0, pytest.param(PERTURB, marks=pytest.mark.slow)], ids=["exact", "perturbed"]
)
@pytest.mark.parametrize("task", sorted(TASKS))
def test_gr1_or_substitute_expert_succeeds(task, perturb):
    _succeeds(task, demonstrator(task), perturb)


def test_perturb_positions_moves_every_position_by_at_most_its_scale():
    env = TabletopEnv("pick_block", cameras=())
    env.reset(seed=0)
    before = env.scene.sim.data.qpos.copy()
    env.perturb_positions(1e-6, np.random.default_rng(0))
    delta = env.scene.sim.data.qpos - before
    env.close()
    assert np.all(np.abs(delta) <= 1e-6)
    assert np.count_nonzero(delta) == delta.size  # every coordinate moved (uniform noise is never exactly 0)


def test_expert_table_counts_the_episodes_it_ran():
    seeds = [0, 1]
    cell = measure_cell("press_button", "panda", seeds)
    env = TabletopEnv("press_button", cameras=())
    direct = [run_expert(env, s) for s in seeds]
    env.close()
    assert cell["trials"] == 2
    assert cell["successes"] == sum(r["success"] for r in direct)
    assert cell["failed_seeds"] == [s for s, r in zip(seeds, direct, strict=True) if not r["success"]]
    table = expert_table(["press_button"], seeds=1, workers=1, progress=False)
    assert [(c["task"], c["robot"], c["trials"]) for c in table["cells"]] == [
        ("press_button", "panda", 1),
        ("press_button", "gr1", 1),
    ]


@pytest.mark.slow
def test_every_expert_reaches_the_target_rate_under_perturbation():
    table = expert_table(seeds=20, perturb=PERTURB, workers=2, progress=False)
    below = {(c["task"], c["robot"]) for c in table["cells"] if c["rate"] < SLOW_FLOOR}
    assert below <= BELOW_TARGET, table["cells"]


def test_expert_reports_done():
    env = TabletopEnv("press_button", cameras=())
    env.reset(seed=0)
    expert = make_expert(env)
    assert not expert.done
    for _ in range(sum(p.steps for p in expert.plan)):
        env.step(expert.act())
    assert expert.done
    env.close()


def test_benchmark_experts_cli(tmp_path, capsys):
    import json

    from framework.cli import main

    out = tmp_path / "experts.json"
    argv = ["benchmark", "experts", "tabletop", "--seeds", "1", "--tasks", "press_button", "--no-progress"]
    assert main([*argv, "--json", "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads(out.read_text())
    assert [(c["task"], c["robot"], c["trials"]) for c in printed["cells"]] == [
        ("press_button", "panda", 1),
        ("press_button", "gr1", 1),
    ]
    assert main(argv) == 0
    assert "press_button" in capsys.readouterr().out
    # a benchmark without scripted experts refuses by name
    assert main(["benchmark", "experts", "robocasa_dc", "--seeds", "1"]) != 0
    assert "RoboCasaBenchmark has no scripted experts" in capsys.readouterr().err
