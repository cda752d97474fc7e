"""Scripted experts: every task's Panda and GR1 expert succeeds on fixed seeds (no cameras)."""

from __future__ import annotations

import pytest

pytest.importorskip("robosuite")

from framework.benchmarks.tabletop.env import TabletopEnv
from framework.benchmarks.tabletop.experts import make_expert, run_expert
from framework.benchmarks.tabletop.plans import make_plan
from framework.benchmarks.tabletop.tasks import TASKS

SEEDS = (0, 1)


def test_every_task_has_a_plan():
    env = TabletopEnv("pick_block", cameras=())
    env.reset(seed=0)
    for task in TASKS:
        if set(TASKS[task].objects) == set(env.spec_task.objects):
            assert make_plan(task, env.scene)
    env.close()


@pytest.mark.parametrize("task", sorted(TASKS))
def test_panda_expert_succeeds(task):
    env = TabletopEnv(task, cameras=())
    for seed in SEEDS:
        result = run_expert(env, seed)
        assert result["success"], (task, seed, result)
        assert result["steps"] <= TASKS[task].max_steps
    env.close()


FAST_GR1 = ("press_button", "pick_block", "push_block")  # one of each recipe, in the default run


def _gr1_expert_succeeds(task: str) -> None:
    robot = "gr1" if TASKS[task].demo_robot is None else TASKS[task].demo_robot
    env = TabletopEnv(task, robot=robot, cameras=())
    for seed in SEEDS:
        result = run_expert(env, seed)
        assert result["success"], (task, robot, seed, result)
    env.close()


@pytest.mark.parametrize("task", FAST_GR1)
def test_gr1_expert_succeeds(task):
    _gr1_expert_succeeds(task)


@pytest.mark.slow
@pytest.mark.parametrize("task", sorted(set(TASKS) - set(FAST_GR1)))
def test_gr1_expert_succeeds_slow(task):
    _gr1_expert_succeeds(task)


def test_expert_reports_done():
    env = TabletopEnv("press_button", cameras=())
    env.reset(seed=0)
    expert = make_expert(env)
    assert not expert.done
    for _ in range(sum(p.steps for p in expert.plan)):
        env.step(expert.act())
    assert expert.done
    env.close()
