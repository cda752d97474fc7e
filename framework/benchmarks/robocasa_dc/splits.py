"""The paper's RoboCasa-DC splits (§5.1) and evaluation seeds (§4: 50 pre-defined seeds per task).

Both unseen lists are quoted from the paper's text. Two things it leaves open, noted here:

- The precision-sensitive split is "five tasks with small TIR", but it is not the five smallest TIR of
  Table 3: TurnOnStove (0.067 %) is seen while PnPCounterToSink (0.153 %) and PnPStoveToCounter
  (0.165 %) are held out. We keep the paper's list.
- The paper does not publish its 50 seed values; ``EVAL_SEEDS`` is 0..49 (passed to RoboCasa v0.2's
  ``create_eval_env(seed=s)``), so results are comparable across dcvla runs but not seed-for-seed with
  the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass

from framework.benchmarks.robocasa_dc.tasks import TASKS

EVAL_SEEDS = tuple(range(50))  # evaluation seeds per task (the paper's own values are not published)


@dataclass(frozen=True)
class RoboCasaSplit:
    """Seen (training) and unseen (evaluation) tasks."""

    name: str  # split name (experiment files and `dcvla benchmark info robocasa_dc`)
    description: str  # how the unseen tasks were chosen
    unseen: tuple[str, ...]  # held-out evaluation tasks

    @property
    def seen(self) -> tuple[str, ...]:
        """The training tasks: every other task."""
        return tuple(t for t in TASKS if t not in self.unseen)


SPLITS: dict[str, RoboCasaSplit] = {
    s.name: s
    for s in (
        RoboCasaSplit(
            "category_balanced",
            "one unseen task from each of five action categories (paper §5.1)",
            ("CloseDrawer", "TurnOffSinkFaucet", "OpenDoubleDoor", "CoffeeServeMug", "PnPCounterToMicrowave"),
        ),
        RoboCasaSplit(
            "precision_sensitive",
            "five unseen tasks with small target interaction ratio (paper §5.1; see splits.py)",
            (
                "TurnOffStove",
                "CoffeePressButton",
                "TurnOffSinkFaucet",
                "PnPCounterToSink",
                "PnPStoveToCounter",
            ),
        ),
        RoboCasaSplit("all_tasks", "every task trained and evaluated on held-out seeds (paper Table 3)", ()),
    )
}
