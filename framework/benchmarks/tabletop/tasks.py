"""The tabletop tasks: instruction, category, scene objects and layout, target region, success predicate.

The first eight are the paper's real-world tasks (App. A, four seen and four unseen), the next four are
extra. Tasks that share objects share a scene family (blocks, cups, buttons, push, ...), and every relevant
object of a family is laid out in the same region whichever task runs, so the instruction and the demo, not
the layout, say which task it is.

The last six form three **demo-needed families** (``TaskSpec.family``): two tasks each with the *same*
instruction, the same scene and layout, and different targets (press the pink or the blue button; push
the red block or the coke can; lift the blue or the green block). Only the demonstration says which target
an episode has: a policy that ignores its demo succeeds on at most half of a family's episodes (its
success on the unambiguous task, halved), which is the chance level of the ``demo_needed`` split.

Predicates read the simulator state of a :class:`scene.TabletopScene` (duck-typed: nothing here imports
robosuite).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from framework.benchmarks.tabletop.layout import HAND_SIDE, REACH, TABLE, TABLE_TOP, Placement
from framework.benchmarks.tabletop.objects import (
    BLOCK_HALF,
    CAN_HEIGHT,
    CUP_HEIGHT,
    PLATE_RADIUS,
    SPECS,
    SQUARE_HALF,
)

LIFT_HEIGHT = 0.05  # an object counts as lifted when its centre is this far above its resting height (m)
PRESS_DEPTH = 0.010  # a button counts as pressed when its cap is this far down (m)
LID_CLOSED = 0.10  # the laptop counts as closed below this lid angle (rad)
YAW = (-0.4, 0.4)  # yaw range of movable objects at reset (rad)


@dataclass(frozen=True)
class TaskSpec:
    """One task of the benchmark."""

    name: str  # registry key
    instruction: str  # language instruction given to the policy
    category: str  # "pick_place" | "stack" | "articulated" | "push"
    split: str  # "seen" | "unseen" (the paper's real-world split) | "extra"
    placements: tuple[Placement, ...]  # scene objects (target and distractors) and where they go
    target: tuple[str, ...]  # object-name prefixes of the target interaction region (geoms, segmentation)
    demo_camera: str  # "front" | "side": the static view that shows the task best
    max_steps: int  # step limit of an evaluation episode (about twice the slowest expert)
    success: Callable[[Any], bool]  # predicate on a TabletopScene
    demo_robot: str | None = None  # substitute cross-embodiment demonstrator (robosuite name), None: the GR1
    family: str | None = (
        None  # demo-needed family: tasks of one instruction and scene, told apart by the demo
    )

    @property
    def objects(self) -> tuple[str, ...]:
        """Every object in the scene, in placement order."""
        return tuple(p.name for p in self.placements)


# --- predicates on the simulator state ---------------------------------------------------------------


def _pos(scene: Any, name: str) -> np.ndarray:
    return scene.object_pose(name)[:3]


def touching(scene: Any, a: str, b: str | None = None) -> bool:
    """Whether object ``a``'s geoms touch object ``b``'s (``b=None``: the robot's, i.e. robot0_/gripper0_)."""
    model, data = scene.sim.model, scene.sim.data
    for i in range(data.ncon):
        contact = data.contact[i]
        names = (model.geom_id2name(contact.geom1) or "", model.geom_id2name(contact.geom2) or "")
        for first, second in (names, names[::-1]):
            if not first.startswith(f"{a}_"):
                continue
            if b is None and second.startswith(("robot0_", "gripper0_")):
                return True
            if b is not None and second.startswith(f"{b}_"):
                return True
    return False


def rest_height(name: str) -> float:
    """Height of an object's centre when it rests on the table."""
    half = {"block": BLOCK_HALF, "cup": CUP_HEIGHT / 2, "can": CAN_HEIGHT / 2}[SPECS[name].kind]
    return TABLE_TOP + half


def lifted(name: str) -> Callable[[Any], bool]:
    """The object is held at least LIFT_HEIGHT above its resting height."""
    return lambda scene: bool(_pos(scene, name)[2] > rest_height(name) + LIFT_HEIGHT)


def stacked(top: str, bottom: str) -> Callable[[Any], bool]:
    """``top`` rests on ``bottom``: aligned in xy, one height above it, touching it, released by the robot."""
    height = 2 * BLOCK_HALF if SPECS[top].kind == "block" else CUP_HEIGHT
    align = 0.022 if SPECS[top].kind == "block" else 0.025

    def check(scene: Any) -> bool:
        d = _pos(scene, top) - _pos(scene, bottom)
        return bool(
            np.hypot(d[0], d[1]) < align
            and 0.75 * height < d[2] < 1.25 * height
            and touching(scene, top, bottom)
            and not touching(scene, top)
        )

    return check


def pressed(button: str) -> Callable[[Any], bool]:
    """The button's cap is at least PRESS_DEPTH down."""
    return lambda scene: bool(scene.sim.data.get_joint_qpos(f"{button}_press") < -PRESS_DEPTH)


def lid_closed(scene: Any) -> bool:
    """The laptop lid is below LID_CLOSED."""
    return bool(scene.sim.data.get_joint_qpos("laptop_hinge") < LID_CLOSED)


def in_square(name: str) -> Callable[[Any], bool]:
    """The object's centre is over the target square and the object is on the table."""

    def check(scene: Any) -> bool:
        d = _pos(scene, name) - _pos(scene, "target_square")
        return bool(
            max(abs(d[0]), abs(d[1])) < SQUARE_HALF and _pos(scene, name)[2] < rest_height(name) + 0.01
        )

    return check


def on_plate(name: str) -> Callable[[Any], bool]:
    """The object rests on the plate (inside its rim, touching it) and the robot has let go."""

    def check(scene: Any) -> bool:
        d = _pos(scene, name) - _pos(scene, "plate")
        return bool(
            np.hypot(d[0], d[1]) < PLATE_RADIUS - 0.01
            and touching(scene, name, "plate")
            and not touching(scene, name)
        )

    return check


# --- scene families: which objects and where ---------------------------------------------------------


def _reach(name: str, yaw: tuple[float, float] = YAW, hand_side: bool = True) -> Placement:
    # hand_side: keep the GR1 hand's side of the object free (objects the GR1 grasps or places onto)
    return Placement(name, REACH, yaw, keep_clear=HAND_SIDE if hand_side else None)


def _table(name: str, yaw: tuple[float, float] = YAW) -> Placement:
    return Placement(name, TABLE, yaw)


BLOCKS = (_reach("blue_block"), _reach("green_block"), _table("red_block"), _table("yellow_block"))
# stack_cups is demonstrated by the Sawyer: only the blue cup (pick_cup) is grasped by the GR1
CUPS = (
    _reach("orange_cup", hand_side=False),
    _reach("green_cup", hand_side=False),
    _reach("blue_cup"),
    _table("red_block"),
)
PICK_COKE = (_reach("coke"), _table("green_block"), _table("blue_cup"), _table("yellow_block"))
BUTTONS = (
    Placement("pink_button", (-0.20, -0.02, -0.29, -0.03)),
    Placement("blue_button", (-0.20, -0.02, -0.29, -0.03)),
    _table("green_block"),
    _table("orange_cup"),
)
LAPTOP = (Placement("laptop", (-0.16, -0.10, -0.22, -0.12)), _table("blue_block"), _table("orange_cup"))
# Push: the square sits 10 cm in front (+x) of two pushable objects, one on each side (random order), so
# the layout does not tell which one the task pushes. The square is far enough forward that the GR1's fist
# can get behind the objects (at 12 cm behind a square at x in [-0.08, -0.03] the start point lay at the
# robot's body and the hand knocked the can off the table).
PUSH = (
    Placement("target_square", (-0.01, 0.03, -0.22, -0.10)),
    Placement("red_block", (-0.105, -0.095, -0.055, 0.055), YAW, relative_to="target_square"),
    Placement("coke", (-0.105, -0.095, -0.055, 0.055), (0.0, 0.0), relative_to="target_square"),
    _table("green_block"),
)
PLATE = (Placement("plate", (-0.12, -0.02, -0.26, -0.08)), _reach("red_block"), _table("blue_block"))

# the instructions of the demo-needed families: they name the action, never the target
WHICH_BUTTON = "Press the button the demonstration presses"
WHICH_PUSH = "Push the object the demonstration pushes onto the yellow square"
WHICH_BLOCK = "Lift the block the demonstration lifts"

TASKS: dict[str, TaskSpec] = {
    spec.name: spec
    for spec in [
        TaskSpec("pick_coke", "Grab the coke can and lift it up", "pick_place", "seen", PICK_COKE,
                 ("coke",), "side", 300, lifted("coke")),
        TaskSpec("stack_blocks", "Stack the blue block on top of the green block", "stack", "seen", BLOCKS,
                 ("blue_block", "green_block"), "side", 700, stacked("blue_block", "green_block")),
        TaskSpec("stack_cups", "Stack the orange cup onto the green cup", "stack", "seen", CUPS,
                 ("orange_cup", "green_cup"), "side", 300, stacked("orange_cup", "green_cup"), "sawyer"),
        TaskSpec("close_laptop", "Close the laptop lid fully", "articulated", "seen", LAPTOP,
                 ("laptop",), "side", 500, lid_closed),
        TaskSpec("pick_block", "Grab the green block and lift it up", "pick_place", "unseen", BLOCKS,
                 ("green_block",), "side", 300, lifted("green_block")),
        TaskSpec("pick_cup", "Grab the blue cup and lift it up", "pick_place", "unseen", CUPS,
                 ("blue_cup",), "side", 300, lifted("blue_cup")),
        TaskSpec("press_button", "Press the pink button", "articulated", "unseen", BUTTONS,
                 ("pink_button",), "front", 200, pressed("pink_button")),
        TaskSpec("stack_blocks_swapped", "Stack the green block on top of the blue block", "stack", "unseen",
                 BLOCKS, ("green_block", "blue_block"), "side", 300, stacked("green_block", "blue_block"),
                 "sawyer"),
        TaskSpec("press_blue_button", "Press the blue button", "articulated", "extra", BUTTONS,
                 ("blue_button",), "front", 200, pressed("blue_button")),
        TaskSpec("push_block", "Push the red block onto the yellow square", "push", "extra", PUSH,
                 ("red_block", "target_square"), "front", 300, in_square("red_block")),
        TaskSpec("push_can", "Push the coke can onto the yellow square", "push", "extra", PUSH,
                 ("coke", "target_square"), "front", 300, in_square("coke")),
        TaskSpec("place_block_on_plate", "Put the red block on the plate", "pick_place", "extra", PLATE,
                 ("red_block", "plate"), "side", 700, on_plate("red_block")),
        # the demo-needed families: one instruction per family, the demo shows the target
        TaskSpec("which_button_pink", WHICH_BUTTON, "articulated", "demo_needed", BUTTONS,
                 ("pink_button",), "front", 200, pressed("pink_button"), family="which_button"),
        TaskSpec("which_button_blue", WHICH_BUTTON, "articulated", "demo_needed", BUTTONS,
                 ("blue_button",), "front", 200, pressed("blue_button"), family="which_button"),
        TaskSpec("which_push_block", WHICH_PUSH, "push", "demo_needed", PUSH,
                 ("red_block", "target_square"), "front", 300, in_square("red_block"), family="which_push"),
        TaskSpec("which_push_can", WHICH_PUSH, "push", "demo_needed", PUSH,
                 ("coke", "target_square"), "front", 300, in_square("coke"), family="which_push"),
        TaskSpec("which_block_blue", WHICH_BLOCK, "pick_place", "demo_needed", BLOCKS,
                 ("blue_block",), "side", 300, lifted("blue_block"), family="which_block"),
        TaskSpec("which_block_green", WHICH_BLOCK, "pick_place", "demo_needed", BLOCKS,
                 ("green_block",), "side", 300, lifted("green_block"), family="which_block"),
    ]
}  # fmt: skip
BASE_TASKS = tuple(name for name, spec in TASKS.items() if spec.family is None)  # the 12 unambiguous tasks
_FAMILY_NAMES = dict.fromkeys(spec.family for spec in TASKS.values() if spec.family is not None)
# demo-needed family -> its tasks (one instruction, one scene, one target each)
FAMILIES = {f: tuple(n for n, spec in TASKS.items() if spec.family == f) for f in _FAMILY_NAMES}


def get_task(name: str) -> TaskSpec:
    """The task ``name``; raises KeyError listing the known tasks."""
    if name not in TASKS:
        raise KeyError(f"unknown tabletop task {name!r}; known: {sorted(TASKS)}")
    return TASKS[name]
