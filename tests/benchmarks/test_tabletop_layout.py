"""Object layouts: pairwise clearances and the keep-clear box of the GR1 hand's side (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest

from framework.benchmarks.tabletop.layout import HAND_SIDE, Placement, sample_layout
from framework.benchmarks.tabletop.objects import SPECS
from framework.benchmarks.tabletop.tasks import BLOCKS, CUPS, PICK_COKE, PLATE


def _box_distance_by_grid(box, dx, dy, n=401):
    """Distance from (dx, dy) to the box, by brute force over a grid of the box's points."""
    xs, ys = np.meshgrid(np.linspace(box[0], box[1], n), np.linspace(box[2], box[3], n))
    return float(np.min(np.hypot(xs - dx, ys - dy)))


@pytest.mark.parametrize(
    "placements", [BLOCKS, CUPS, PICK_COKE, PLATE], ids=["blocks", "cups", "coke", "plate"]
)
def test_no_object_reaches_into_a_keep_clear_box(placements):
    boxes = {p.name: p.keep_clear for p in placements if p.keep_clear is not None}
    assert boxes, "every family with a grasped object keeps the hand's side clear"
    for seed in range(60):
        layout = sample_layout(placements, np.random.default_rng(seed))
        for owner, box in boxes.items():
            ox, oy, _ = layout[owner]
            for other, (x, y, _) in layout.items():
                if other != owner:
                    # a grid point is at most half a cell off the box's nearest point: 1e-3 of slack
                    assert _box_distance_by_grid(box, x - ox, y - oy) >= SPECS[other].radius - 1e-3, (
                        seed,
                        owner,
                        other,
                    )


def test_keep_clear_box_is_refused_by_hand():
    # a block 5 cm to the -y side of another (clear by radii, 0.07 apart needed: 0.05 is not) and one 9 cm
    # away (clear by radii, but inside the other's hand side box: y in [-0.10, -0.02] -> disc of 0.035)
    first = Placement("blue_block", (0.0, 0.0, 0.0, 0.0), keep_clear=HAND_SIDE)
    for dy, allowed in ((-0.09, False), (-0.16, True), (0.08, True)):
        second = Placement("green_block", (0.0, 0.0, dy, dy))
        if allowed:
            layout = sample_layout([first, second], np.random.default_rng(0))
            assert layout["green_block"][1] == pytest.approx(dy)
        else:
            with pytest.raises(RuntimeError, match="no valid layout"):
                sample_layout([first, second], np.random.default_rng(0), tries=3)
