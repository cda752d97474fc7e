"""Seeded object layouts on the tabletop: regions, placements and a rejection sampler (no robosuite needed).

Objects a task grasps are laid out inside :data:`REACH`, where the GR1's right hand grasps reliably: the
side grasp puts the grip site 6.5 cm behind and 3.5 cm right of the object, and a block at x = -0.20 left
the hand too close to the body to descend (stack.md's press region x in [-0.20, 0.00], y in [-0.30, 0.00]
is the wider one buttons use). The Panda reaches the whole table. Distractors may also use the rest of the
table (:data:`TABLE`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from framework.benchmarks.tabletop.objects import SPECS

TABLE_FULL_SIZE = (0.4, 0.6, 0.05)  # table extent x, y, z (m), the GR1 recipe
TABLE_OFFSET = (-0.05, -0.15, 0.97)  # table top centre (m), the GR1 recipe
TABLE_TOP = TABLE_OFFSET[2]  # height of the table surface
REACH = (-0.13, 0.0, -0.25, -0.07)  # x_lo, x_hi, y_lo, y_hi: where the GR1 right hand grasps reliably (world)
TABLE = (-0.22, 0.12, -0.42, 0.12)  # x_lo, x_hi, y_lo, y_hi: the usable table top (distractors)
# offsets from an object the GR1 grasps that stay free for its hand (x_lo, x_hi, y_lo, y_hi): the hand comes
# down on the object's -y side, its fingers reaching 8 cm past the object's centre in +x; an object there was
# pushed away by the descending hand or stopped it (measured: the GR1 failed 8 of 20 pick_block seeds)
HAND_SIDE = (-0.08, 0.09, -0.10, -0.02)


@dataclass(frozen=True)
class Placement:
    """Where one object may be put at reset."""

    name: str  # object name (a key of objects.SPECS)
    region: tuple[float, float, float, float]  # x_lo, x_hi, y_lo, y_hi (world, or offsets if relative_to)
    yaw: tuple[float, float] = (0.0, 0.0)  # yaw range about +z (rad)
    relative_to: str | None = None  # region is an offset from this (earlier placed) object's position
    # x_lo, x_hi, y_lo, y_hi offsets from the object that no other object may reach into (None: no such box)
    keep_clear: tuple[float, float, float, float] | None = None


def _reaches_into(box: tuple[float, float, float, float], dx: float, dy: float, radius: float) -> bool:
    """Whether a disc of ``radius`` at (dx, dy) from an object reaches into its ``box`` (offsets)."""
    x_lo, x_hi, y_lo, y_hi = box
    nearest_x, nearest_y = min(max(dx, x_lo), x_hi), min(max(dy, y_lo), y_hi)
    return bool(np.hypot(dx - nearest_x, dy - nearest_y) < radius)


def _free(p: Placement, x: float, y: float, layout: dict, placements: dict[str, Placement]) -> bool:
    """Whether ``p`` at (x, y) keeps its clearances: to every placed object, and of keep-clear boxes."""
    for other, (ox, oy, _) in layout.items():
        if np.hypot(x - ox, y - oy) < SPECS[p.name].radius + SPECS[other].radius:
            return False
        box = placements[other].keep_clear
        if box is not None and _reaches_into(box, x - ox, y - oy, SPECS[p.name].radius):
            return False
        if p.keep_clear is not None and _reaches_into(p.keep_clear, ox - x, oy - y, SPECS[other].radius):
            return False
    return True


def sample_layout(
    placements: Sequence[Placement], rng: np.random.Generator, tries: int = 200
) -> dict[str, tuple[float, float, float]]:
    """Sample ``{name: (x, y, yaw)}``: objects apart by their clearance radii, none in a keep-clear box.

    No object's clearance disc reaches into another's ``keep_clear`` box.

    Objects are placed in order; one that finds no free spot in ``tries`` draws restarts the whole layout.

    Raises:
        RuntimeError: No valid layout in 50 restarts (the regions are too small for the objects).
    """
    by_name = {p.name: p for p in placements}
    for _ in range(50):
        layout: dict[str, tuple[float, float, float]] = {}
        for p in placements:
            x_lo, x_hi, y_lo, y_hi = p.region
            if p.relative_to is not None:
                bx, by, _ = layout[p.relative_to]
                x_lo, x_hi, y_lo, y_hi = bx + x_lo, bx + x_hi, by + y_lo, by + y_hi
            for _ in range(tries):
                x, y = rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi)
                if _free(p, x, y, layout, by_name):
                    layout[p.name] = (float(x), float(y), float(rng.uniform(*p.yaw)))
                    break
            else:
                break
        if len(layout) == len(placements):
            return layout
    raise RuntimeError(f"no valid layout for {[p.name for p in placements]}")


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` about +z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
