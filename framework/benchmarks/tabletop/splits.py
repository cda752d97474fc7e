"""Task splits of the tabletop benchmark: which tasks train a policy and which evaluate it, unseen.

Four splits, three in the paper's two styles and one that needs the demo:

- ``real_world``: the paper's real-world benchmark (App. A): four seen tasks (Pick Coke, Stack Blocks,
  Stack Cups, Close Laptop) and four unseen ones built by recombining their skills and objects (Pick
  Block, Pick Cup), a new contact interaction (Press Button) and swapped roles (Stack Blocks in Swapped
  Order). Only the four seen tasks are trained on.
- ``category_balanced``: RoboCasa-DC's first split style (§5.1, after Meta-World): one unseen task from
  each action category; every other task trains.
- ``precision_sensitive``: RoboCasa-DC's second style (after RVT-2, PartInstruct): the unseen tasks are
  those with the smallest target interaction ratio (TIR, :mod:`framework.benchmarks.tabletop.tir`);
  every other task trains. The list is fixed here and a test checks it against the measured TIRs.
- ``demo_needed``: the demo-needed families (:data:`~framework.benchmarks.tabletop.tasks.FAMILIES`), all
  trained, evaluated on held-out seeds: each family's instruction does not say the target, the demo does.

The first three splits cover the twelve unambiguous tasks (:data:`BASE_TASKS`), the last the families.
"""

from __future__ import annotations

from dataclasses import dataclass

from framework.benchmarks.tabletop.tasks import BASE_TASKS, FAMILIES, TASKS
from framework.core.errors import InvalidInputError


@dataclass(frozen=True)
class Split:
    """Seen (training) and unseen (evaluation) tasks."""

    name: str  # split name
    unseen: tuple[str, ...]  # evaluation tasks, never trained on
    seen: tuple[str, ...]  # training tasks
    description: str  # what the split tests

    def __post_init__(self) -> None:
        overlap = set(self.unseen) & set(self.seen)
        unknown = [t for t in (*self.unseen, *self.seen) if t not in TASKS]
        if overlap or unknown:
            raise ValueError(f"split {self.name}: overlap {sorted(overlap)}, unknown tasks {unknown}")


def _rest(unseen: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(t for t in BASE_TASKS if t not in unseen)


_REAL_WORLD_UNSEEN = ("pick_block", "pick_cup", "press_button", "stack_blocks_swapped")
_CATEGORY_UNSEEN = ("pick_cup", "stack_blocks_swapped", "press_button", "push_can")
PRECISION_UNSEEN = ("pick_block", "press_blue_button", "pick_cup", "press_button")  # the 4 smallest TIRs
SPLITS: dict[str, Split] = {
    "real_world": Split(
        "real_world",
        _REAL_WORLD_UNSEEN,
        ("pick_coke", "stack_blocks", "stack_cups", "close_laptop"),
        "the paper's real-world benchmark: 4 seen tasks, 4 unseen recombinations",
    ),
    "category_balanced": Split(
        "category_balanced",
        _CATEGORY_UNSEEN,
        _rest(_CATEGORY_UNSEEN),
        "one unseen task per action category (pick_place, stack, articulated, push)",
    ),
    "precision_sensitive": Split(
        "precision_sensitive",
        PRECISION_UNSEEN,
        _rest(PRECISION_UNSEEN),
        "the unseen tasks with the smallest target interaction ratio (TIR)",
    ),
    "demo_needed": Split(
        "demo_needed",
        (),
        tuple(t for family in FAMILIES.values() for t in family),
        "three families of two targets under one instruction: only the demo says which; evaluated on "
        "held-out seeds (a policy that ignores its demo: at most 1/2 of its success on the targets)",
    ),
}


def get_split(name: str) -> Split:
    """The split called ``name``.

    Raises:
        InvalidInputError: No such split.
    """
    if name not in SPLITS:
        raise InvalidInputError(f"unknown tabletop split {name!r}; known: {', '.join(SPLITS)}")
    return SPLITS[name]


def generation_tasks(split: str | None, tasks: list[str] | tuple[str, ...] | None) -> tuple[str, ...]:
    """The tasks a generation covers: ``tasks`` if given, else every task of ``split``, else BASE_TASKS."""
    if tasks:
        return tuple(tasks)
    if split is not None:
        chosen = get_split(split)
        return tuple(t for t in TASKS if t in chosen.seen or t in chosen.unseen)
    return BASE_TASKS


def trained_tasks(split: str | None, tasks: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """The tasks among ``tasks`` a generation trains on: the split's seen ones, or all without a split."""
    if split is None:
        return tuple(tasks)
    seen = get_split(split).seen
    return tuple(t for t in tasks if t in seen)
