"""One embodiment-agnostic waypoint plan per task, read from the simulator state at reset.

A plan is a list of :class:`Phase`: a world target for the hand's *working point* (the centre of a grasped
object, or the spot a closed hand touches), the hand mode ("grasp": open/closed hand around an object;
"fist": a closed hand that presses or pushes), a step budget and a tolerance that ends the phase early.
The executors in ``experts.py`` turn the working point into their own end-effector target (the GR1 adds its
measured grasp and fist offsets, the Panda's grip site is the working point) and produce actions. Push
phases track the pushed object live and steer it onto the goal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from framework.benchmarks.tabletop.layout import TABLE_TOP
from framework.benchmarks.tabletop.objects import (
    BLOCK_HALF,
    BUTTON_BASE_HALF,
    BUTTON_CAP_RISE,
    CAN_HEIGHT,
    CAN_RADIUS,
    CUP_HEIGHT,
    CUP_RADIUS,
    LAPTOP_HALF,
    LAPTOP_LID_THICK,
    PLATE_HALF_HEIGHT,
    SPECS,
)
from framework.benchmarks.tabletop.tasks import rest_height

HOVER = 0.08  # height of the approach point above a grasp point (m)
LIFT = 0.15  # lift height of pick tasks (m)
CARRY = 0.10  # clearance above the place target while carrying (m)


@dataclass(frozen=True)
class Push:
    """Live steering of a push phase: aim past the object, corrected against its sideways error."""

    obj: str  # the pushed object
    goal: tuple[float, float]  # where its centre should end up (world xy)
    height: float  # working-point height while pushing (m)
    lead: float = 0.03  # aim this far past the object's current centre along the push direction (m)
    gain: float = 2.0  # times the sideways error subtracted from the aim (stack.md recipe)
    done_within: float = 0.012  # the phase ends once the object is this close to the goal (m)


@dataclass(frozen=True)
class Phase:
    """One waypoint of a plan."""

    name: str  # what the phase does ("above", "descend", "close", ...)
    point: tuple[float, float, float]  # world target of the working point (ignored while pushing)
    mode: str  # "grasp" (hand around an object) | "fist" (closed hand presses / pushes)
    closed: bool  # hand / gripper closed during the phase
    steps: int  # step budget (also the exact length when tol == 0)
    tol: float = 0.0  # end early once the working point is within tol of the target (0: never)
    radius: float = BLOCK_HALF  # half width of the grasped object (the GR1 offsets its hand by it)
    push: Push | None = None  # live push steering instead of a fixed point
    relative: bool = False  # ``point`` is an offset from where the working point was when the phase began
    rise_to: float | None = None  # relative phases: go straight up to at least this height (world z)
    holds: str | None = None  # the object in the hand: steer its centre (not the hand) onto ``point``


def _p(
    v: np.ndarray | tuple, dx: float = 0.0, dy: float = 0.0, dz: float = 0.0
) -> tuple[float, float, float]:
    return (float(v[0]) + dx, float(v[1]) + dy, float(v[2]) + dz)


def _half_width(name: str) -> float:
    return {"block": BLOCK_HALF, "cup": CUP_RADIUS, "can": CAN_RADIUS}[SPECS[name].kind]


def _grasp_height(name: str) -> float:
    """Where the working point grasps the object, relative to its centre (the cup's wall near the top)."""
    return {"block": 0.0, "cup": 0.01, "can": 0.01}[SPECS[name].kind]


def pick(obj: str, pos: np.ndarray) -> list[Phase]:
    """Approach above, descend, settle and close the hand around ``obj`` resting at ``pos``.

    The hand settles at the grasp point before it closes (the GR1's hand still swung after its descent).
    """
    r = _half_width(obj)
    g = pos + np.array([0.0, 0.0, _grasp_height(obj)])
    return [
        Phase("above", _p(g, dz=HOVER), "grasp", False, 60, 0.01, r),
        Phase("descend", _p(g), "grasp", False, 50, 0.007, r),
        Phase("settle", _p(g), "grasp", False, 30, 0.005, r),
        Phase("close", _p(g), "grasp", True, 25, 0.0, r),
    ]


def pick_and_lift(obj: str, pos: np.ndarray) -> list[Phase]:
    """:func:`pick`, then lift LIFT and hold."""
    r = _half_width(obj)
    top = pos + np.array([0.0, 0.0, _grasp_height(obj) + LIFT])
    return [
        *pick(obj, pos),
        Phase("lift", _p(top), "grasp", True, 60, 0.01, r),
        Phase("hold", _p(top), "grasp", True, 20, 0.0, r),
    ]


def pick_and_place(obj: str, pos: np.ndarray, place: np.ndarray) -> list[Phase]:
    """:func:`pick`, carry above ``place`` (the object's centre when placed), lower, release, retreat."""
    r = _half_width(obj)
    dz = _grasp_height(obj)
    lifted = np.array([pos[0], pos[1], place[2] + CARRY + dz])
    over = np.array([place[0], place[1], place[2] + CARRY + dz])
    at = place + np.array([0.0, 0.0, dz + 0.004])
    return [
        *pick(obj, pos),
        Phase("lift", _p(lifted), "grasp", True, 60, 0.015, r, holds=obj),
        Phase("carry", _p(over), "grasp", True, 70, 0.008, r, holds=obj),
        Phase("lower", _p(at), "grasp", True, 50, 0.004, r, holds=obj),
        Phase("release", _p(at), "grasp", False, 20, 0.0, r),
        Phase("retreat", _p(at, dz=0.08), "grasp", False, 40, 0.015, r),
    ]


def press(cap_top: np.ndarray) -> list[Phase]:
    """Hover above the cap, press 2 cm below its top, hold, rise."""
    return [
        Phase("above", _p(cap_top, dz=0.05), "fist", True, 70, 0.008),
        Phase("press", _p(cap_top, dz=-0.02), "fist", True, 60, 0.0),
        Phase("rise", _p(cap_top, dz=0.05), "fist", True, 30, 0.01),
    ]


def push(obj: str, pos: np.ndarray, goal: np.ndarray, top: float) -> list[Phase]:
    """Rise, go above a point behind ``obj`` (away from ``goal``), lower, push it onto ``goal``, rise.

    ``top`` is the height of the tallest object in the way: the hand first rises in place and travels
    above it, so it cannot sweep an object away on its way behind the pushed one.
    """
    d = goal[:2] - pos[:2]
    d /= np.linalg.norm(d)
    height = TABLE_TOP + 0.02
    behind = 0.085  # start this far behind the object's centre (the fist's touching point)
    clear = max(top, TABLE_TOP) + 0.05
    start = np.array([pos[0] - behind * d[0], pos[1] - behind * d[1], clear])
    low = np.array([start[0], start[1], height])
    steer = Push(obj, (float(goal[0]), float(goal[1])), height)
    return [
        Phase("up", (0.0, 0.0, 0.0), "fist", True, 25, 0.0, relative=True, rise_to=clear),
        Phase("behind", _p(start), "fist", True, 50, 0.01),
        Phase("lower", _p(low), "fist", True, 40, 0.006),
        Phase("push", _p(low), "fist", True, 150, 0.0, push=steer),
        Phase("rise", _p(low, dz=0.08), "fist", True, 30, 0.015),
    ]


def close_lid(body: np.ndarray, angle: float) -> list[Phase]:
    """Go over the open lid's top edge, behind it, and sweep it shut along its closing arc."""
    bx, _, bz = LAPTOP_HALF
    hinge = body + np.array([bx, 0.0, bz + LAPTOP_LID_THICK])
    length = 2 * bx

    def on_lid(q: float, along: float, out: float) -> np.ndarray:
        # a point ``along`` of the lid length from the hinge, ``out`` off its back face, at lid angle q
        u = np.array([-np.cos(q), 0.0, np.sin(q)])
        n = np.array([np.sin(q), 0.0, np.cos(q)])
        return hinge + along * length * u + out * n

    edge = on_lid(angle, 1.0, 0.0)
    phases = [
        Phase("over", _p(edge, dx=-0.02, dz=0.06), "fist", True, 70, 0.012),
        Phase("behind", _p(on_lid(angle, 0.9, 0.05), dz=0.02), "fist", True, 50, 0.01),
    ]
    for i, q in enumerate(np.linspace(angle - 0.25, 0.0, 5)):
        phases.append(Phase(f"sweep{i}", _p(on_lid(q, 0.8, -0.005)), "fist", True, 30, 0.012))
    phases += [
        Phase("press", _p(on_lid(0.0, 0.6, -0.01)), "fist", True, 20, 0.0),
        Phase("rise", _p(on_lid(0.0, 0.6, 0.08)), "fist", True, 30, 0.015),
    ]
    return phases


# the object each pick-and-lift, press and push task acts on (the demo-needed families reuse these plans)
LIFTED = {
    "pick_coke": "coke",
    "pick_block": "green_block",
    "pick_cup": "blue_cup",
    "which_block_blue": "blue_block",
    "which_block_green": "green_block",
}
PRESSED = {
    "press_button": "pink_button",
    "press_blue_button": "blue_button",
    "which_button_pink": "pink_button",
    "which_button_blue": "blue_button",
}
PUSHED = {
    "push_block": "red_block",
    "push_can": "coke",
    "which_push_block": "red_block",
    "which_push_can": "coke",
}


def make_plan(task: str, scene: Any) -> list[Phase]:
    """The plan of ``task`` from the current (reset) state of ``scene`` (a TabletopScene)."""

    def pos(name: str) -> np.ndarray:
        return np.array(scene.object_pose(name)[:3])

    if task in LIFTED:
        return pick_and_lift(LIFTED[task], pos(LIFTED[task]))
    if task in ("stack_blocks", "stack_blocks_swapped", "stack_cups"):
        top, bottom = {
            "stack_blocks": ("blue_block", "green_block"),
            "stack_blocks_swapped": ("green_block", "blue_block"),
            "stack_cups": ("orange_cup", "green_cup"),
        }[task]
        height = 2 * BLOCK_HALF if SPECS[top].kind == "block" else CUP_HEIGHT
        return pick_and_place(top, pos(top), pos(bottom) + np.array([0.0, 0.0, height]))
    if task == "place_block_on_plate":
        place = pos("plate")
        place[2] = place[2] + PLATE_HALF_HEIGHT + BLOCK_HALF
        return pick_and_place("red_block", pos("red_block"), place)
    if task in PRESSED:
        cap_top = pos(PRESSED[task]) + np.array([0.0, 0.0, BUTTON_BASE_HALF[2] + BUTTON_CAP_RISE])
        return press(cap_top)
    if task in PUSHED:
        obj = PUSHED[task]
        p = pos(obj)
        p[2] = rest_height(obj)
        top = TABLE_TOP + CAN_HEIGHT  # travel above both pushable objects (the can is the taller)
        return push(obj, p, pos("target_square"), top)
    if task == "close_laptop":
        return close_lid(pos("laptop"), float(scene.sim.data.get_joint_qpos("laptop_hinge")))
    raise KeyError(f"no plan for task {task!r}")
