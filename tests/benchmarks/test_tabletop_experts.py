"""Scripted experts: every task's Panda and GR1 (or substitute demonstrator) expert succeeds on fixed seeds.

The default run checks seed 0 of every task for both embodiments (physics only, no cameras); seed 1 is in
the ``slow`` run.
"""

from __future__ import annotations

import pytest

pytest.importorskip("robosuite")

from framework.benchmarks.tabletop.env import TabletopEnv
from framework.benchmarks.tabletop.experts import make_expert, run_expert
from framework.benchmarks.tabletop.plans import make_plan
from framework.benchmarks.tabletop.tasks import TASKS

SEEDS = (pytest.param(0, id="seed0"), pytest.param(1, id="seed1", marks=pytest.mark.slow))


def test_every_task_has_a_plan():
    env = TabletopEnv("pick_block", cameras=())
    env.reset(seed=0)
    for task in TASKS:
        if set(TASKS[task].objects) == set(env.spec_task.objects):
            assert make_plan(task, env.scene)
    env.close()


def _succeeds(task: str, robot: str, seed: int) -> None:
    env = TabletopEnv(task, robot=robot, cameras=())
    result = run_expert(env, seed)
    env.close()
    assert result["success"], (task, robot, seed, result)
    assert result["steps"] <= TASKS[task].max_steps


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("task", sorted(TASKS))
def test_panda_expert_succeeds(task, seed):
    _succeeds(task, "panda", seed)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("task", sorted(TASKS))
def test_gr1_or_substitute_expert_succeeds(task, seed):
    _succeeds(task, TASKS[task].demo_robot or "gr1", seed)


def test_expert_reports_done():
    env = TabletopEnv("press_button", cameras=())
    env.reset(seed=0)
    expert = make_expert(env)
    assert not expert.done
    for _ in range(sum(p.steps for p in expert.plan)):
        env.step(expert.act())
    assert expert.done
    env.close()
