"""Splits, TIR metadata and ``dcvla benchmark info tabletop``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from framework.benchmarks.tabletop.splits import SPLITS, get_split
from framework.benchmarks.tabletop.tasks import BASE_TASKS, FAMILIES, TASKS
from framework.benchmarks.tabletop.tir import TIR_SEEDS, load_tir, measure_tir
from framework.core.errors import InvalidInputError


def test_the_paper_real_world_split() -> None:
    split = get_split("real_world")
    assert split.seen == ("pick_coke", "stack_blocks", "stack_cups", "close_laptop")
    assert split.unseen == ("pick_block", "pick_cup", "press_button", "stack_blocks_swapped")
    instructions = {t: TASKS[t].instruction for t in (*split.seen, *split.unseen)}
    assert instructions["pick_coke"] == "Grab the coke can and lift it up"
    assert instructions["stack_blocks_swapped"] == "Stack the green block on top of the blue block"
    assert instructions["press_button"] == "Press the pink button"


def test_robocasa_style_splits_cover_every_base_task() -> None:
    for name in ("category_balanced", "precision_sensitive"):
        split = SPLITS[name]
        assert set(split.seen) | set(split.unseen) == set(BASE_TASKS)
        assert not set(split.seen) & set(split.unseen)
    balanced = SPLITS["category_balanced"]
    categories = [TASKS[t].category for t in balanced.unseen]
    assert len(set(categories)) == len(categories) == len({TASKS[t].category for t in BASE_TASKS})
    with pytest.raises(InvalidInputError, match="unknown tabletop split"):
        get_split("kitchen")


def test_precision_split_holds_out_the_smallest_tir_tasks() -> None:
    tir = load_tir()
    assert set(tir) == set(TASKS)
    assert all(0.0 < v < 0.2 for v in tir.values())
    unseen = SPLITS["precision_sensitive"].unseen
    base = {t: tir[t] for t in BASE_TASKS}
    smallest = sorted(base, key=base.get)[: len(unseen)]
    assert set(unseen) == set(smallest)
    assert max(tir[t] for t in unseen) < min(tir[t] for t in BASE_TASKS if t not in unseen)
    for family in FAMILIES.values():  # a family's tasks are measured like the base task of their target
        assert all(0.0 < tir[t] < 0.2 for t in family)


def test_the_demo_needed_split_trains_every_family_and_evaluates_held_out_seeds() -> None:
    split = get_split("demo_needed")
    assert split.unseen == () and set(split.seen) == {t for f in FAMILIES.values() for t in f}
    assert set(FAMILIES) == {"which_button", "which_push", "which_block"}
    for tasks in FAMILIES.values():
        assert len(tasks) == 2 and len({TASKS[t].instruction for t in tasks}) == 1
        assert len({TASKS[t].target for t in tasks}) == 2
    assert not set(split.seen) & {t for s in SPLITS.values() if s.name != "demo_needed" for t in s.seen}


def test_a_family_acts_on_a_placed_object_of_its_own_per_task() -> None:
    """The demo-feature probe's "where": each family task's acted object is placed in its scene (its
    position is in every episode's initial_state) and differs between the family's tasks."""
    from framework.benchmarks.tabletop.benchmark import TabletopBenchmark, TabletopBenchmarkConfig

    bench = TabletopBenchmark(TabletopBenchmarkConfig(split="demo_needed"), Path("unused"))
    expected = {"which_button": {"pink_button", "blue_button"}, "which_push": {"red_block", "coke"}}
    expected["which_block"] = {"blue_block", "green_block"}
    for family, tasks in FAMILIES.items():
        acted = {bench.acted_object(t) for t in tasks}
        assert acted == expected[family]
        assert all(bench.acted_object(t) in {p.name for p in TASKS[t].placements} for t in tasks)


# TIR tolerance: a few pixels of the 128 x 128 view per seed. The layouts are pure functions of the seed, but
# the renderer (Mesa llvmpipe) and MuJoCo's arithmetic may round differently on another CPU type.
TIR_TOLERANCE = 3e-4


def test_stored_tir_matches_the_simulator() -> None:
    """The committed metadata is what the segmentation gives now (one task here; -m slow: all)."""
    pytest.importorskip("robosuite")
    measured = measure_tir("pick_block", TIR_SEEDS)
    assert measured == pytest.approx(load_tir()["pick_block"], abs=TIR_TOLERANCE)


@pytest.mark.slow
def test_stored_tir_matches_the_simulator_for_every_task() -> None:
    pytest.importorskip("robosuite")
    stored = load_tir()
    for task in TASKS:
        assert measure_tir(task, TIR_SEEDS) == pytest.approx(stored[task], abs=TIR_TOLERANCE), task


def test_benchmark_info_cli(capsys) -> None:
    from framework.cli import main

    assert main(["benchmark", "info", "tabletop", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert [t["name"] for t in info["tasks"]] == list(TASKS)
    press = next(t for t in info["tasks"] if t["name"] == "press_button")
    assert press["instruction"] == "Press the pink button" and press["tir"] == load_tir()["press_button"]
    assert press["splits"] == {
        "real_world": "unseen",
        "category_balanced": "unseen",
        "precision_sensitive": "unseen",
        "demo_needed": None,
    }
    assert set(info["splits"]) == set(SPLITS)
    pink = next(t for t in info["tasks"] if t["name"] == "which_button_pink")
    assert pink["family"] == "which_button" and pink["splits"]["demo_needed"] == "seen"
    assert info["families"]["which_button"]["chance"] == 0.5
    assert main(["benchmark", "info", "tabletop"]) == 0
    assert "precision_sensitive" in capsys.readouterr().out


def test_generation_covers_a_split_with_eval_seeds_for_unseen_and_held_out_seen_tasks() -> None:
    from framework.benchmarks.tabletop.generate import GenerationConfig, slots
    from framework.benchmarks.tabletop.splits import generation_tasks

    tasks = generation_tasks("real_world", None)
    assert set(tasks) == set(SPLITS["real_world"].seen) | set(SPLITS["real_world"].unseen)
    assert generation_tasks(None, ["push_can"]) == ("push_can",)
    assert generation_tasks(None, None) == BASE_TASKS
    assert set(generation_tasks("demo_needed", None)) == set(SPLITS["demo_needed"].seen)
    made = slots(GenerationConfig(tasks=tasks, split="real_world", episodes=2, eval_seeds=1))
    assert {s.task for s in made if s.split == "train"} == set(SPLITS["real_world"].seen)
    # every task of the split gets evaluation seeds: the unseen tasks, and held-out seeds of the seen ones
    assert {s.task for s in made if s.split == "eval"} == set(SPLITS["real_world"].unseen) | set(
        SPLITS["real_world"].seen
    )
    assert len(made) == 4 * 2 + 8 * 1
