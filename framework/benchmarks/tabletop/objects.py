"""The tabletop objects as robosuite objects: blocks, cups, a can, buttons, a laptop, a square, a plate.

Each object is a ``MujocoXMLObject`` built from an XML string written here (one temporary file per object,
parsed at once and then no longer needed), so sizes and colours live in one place. robosuite prefixes every
body, joint and geom name with ``"<object name>_"``; segmentation and success checks rely on that prefix.

Movable objects (blocks, cups, can) get one free joint. Fixtures (buttons, laptop, target square, plate) have
no free joint: the scene places their root body in ``model.body_pos`` at each reset, as robosuite's Door
environment does. The articulated ones carry real MuJoCo joints: the button cap slides on a vertical spring
joint (``<name>_press``), the laptop lid turns on a hinge (``<name>_hinge``).

Cup choice: an open cup (a bottom disc plus a ring of 12 wall boxes), the same size for every colour, so a cup
stacks by resting its bottom on another cup's rim. It is graspable by a parallel gripper from above (5 cm
across) and by the GR1 hand from the side, like a block.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from framework.benchmarks.tabletop import import_robosuite

if TYPE_CHECKING:
    from robosuite.models.objects import MujocoXMLObject

BLOCK_HALF = 0.022  # half edge of every block (4.4 cm cubes)
CUP_RADIUS = 0.025  # outer radius of a cup
CUP_HEIGHT = 0.06  # outer height of a cup
CUP_WALL = 0.005  # wall thickness of a cup
CAN_RADIUS = 0.026  # coke can radius (a slim can that both the gripper and the GR1 hand close around)
CAN_HEIGHT = 0.10  # coke can height
BUTTON_BASE_HALF = (0.035, 0.035, 0.012)  # half sizes of a button's base box
BUTTON_CAP_RADIUS = 0.02  # radius of the button cap
BUTTON_HOLE = 0.023  # half edge of the square hole in the base the cap sinks into
BUTTON_CAP_HALF = 0.01  # half height of the cap
BUTTON_CAP_RISE = 0.016  # how far the cap top stands above the base top at rest
BUTTON_RANGE = (-0.018, 0.002)  # slide range of the cap (m); at -0.018 the cap bottom meets the table
BUTTON_STIFFNESS = 300.0  # spring stiffness of the cap (N/m)
BUTTON_DAMPING = 3.0  # damping of the cap joint
LAPTOP_HALF = (0.06, 0.08, 0.007)  # half sizes of the laptop base (x depth, y width, z thickness)
LAPTOP_LID_THICK = 0.004  # half thickness of the lid
LAPTOP_OPEN = 1.2  # lid angle at reset (rad; 0 is closed)
LAPTOP_DAMPING = 0.5  # hinge damping
LAPTOP_FRICTIONLOSS = 0.03  # hinge dry friction (N m): keeps a bumped lid where it is, yields to a push
SQUARE_HALF = 0.05  # half edge of the flat target square
PLATE_RADIUS = 0.06  # plate radius
PLATE_HALF_HEIGHT = 0.005  # plate half thickness

COLORS: dict[str, tuple[float, float, float, float]] = {
    "blue": (0.15, 0.3, 0.9, 1.0),
    "green": (0.15, 0.7, 0.2, 1.0),
    "red": (0.85, 0.1, 0.1, 1.0),
    "yellow": (0.95, 0.85, 0.1, 1.0),
    "orange": (1.0, 0.5, 0.05, 1.0),
    "pink": (1.0, 0.45, 0.75, 1.0),
    "grey": (0.55, 0.55, 0.58, 1.0),
    "dark": (0.12, 0.12, 0.14, 1.0),
    "white": (0.92, 0.92, 0.9, 1.0),
    "silver": (0.8, 0.8, 0.82, 1.0),
}
_FRICTION = "1.0 0.005 0.0001"  # sliding, torsional, rolling friction of movable objects
_SOLID = f'group="0" friction="{_FRICTION}" condim="4" solref="0.01 1" solimp="0.95 0.99 0.001"'


@dataclass(frozen=True)
class ObjectSpec:
    """What the scene needs to know about one object besides its XML."""

    name: str  # object name (the robosuite prefix of its bodies, joints and geoms)
    kind: str  # "block" | "cup" | "can" | "button" | "laptop" | "square" | "plate"
    color: str  # key of COLORS
    fixture: bool  # no free joint; the scene sets its body position at reset
    radius: float  # horizontal clearance radius used by the layout sampler (m)


def _rgba(color: str) -> str:
    return " ".join(f"{c:g}" for c in COLORS[color])


def _sites(bottom: float, top: float, radius: float) -> str:
    return (
        f'<site rgba="0 0 0 0" size="0.005" pos="0 0 {bottom:g}" name="bottom_site"/>'
        f'<site rgba="0 0 0 0" size="0.005" pos="0 0 {top:g}" name="top_site"/>'
        f'<site rgba="0 0 0 0" size="0.005" pos="{radius:g} {radius:g} 0" name="horizontal_radius_site"/>'
    )


def _wrap(name: str, body: str, sites: str) -> str:
    return (
        f'<mujoco model="{name}"><worldbody><body><body name="object">{body}</body>{sites}</body>'
        "</worldbody></mujoco>"
    )


def block_xml(color: str) -> str:
    """A cube of edge ``2 * BLOCK_HALF``."""
    h = BLOCK_HALF
    body = f'<geom name="body" type="box" size="{h} {h} {h}" rgba="{_rgba(color)}" density="600" {_SOLID}/>'
    return _wrap("block", body, _sites(-h, h, h))


def cup_xml(color: str, segments: int = 12) -> str:
    """An open cup: a bottom disc and ``segments`` wall boxes around it; origin at the cup's centre."""
    r, hz, t = CUP_RADIUS, CUP_HEIGHT / 2, CUP_WALL
    bottom = 0.004
    geoms = [
        f'<geom name="bottom" type="cylinder" size="{r - 0.001:g} {bottom:g}" pos="0 0 {-hz + bottom:g}" '
        f'rgba="{_rgba(color)}" density="500" {_SOLID}/>'
    ]
    half_width = (r - t / 2) * math.tan(math.pi / segments) + 0.001
    for i in range(segments):
        a = 2 * math.pi * i / segments
        x, y = (r - t / 2) * math.cos(a), (r - t / 2) * math.sin(a)
        geoms.append(
            f'<geom name="wall{i}" type="box" size="{t / 2:g} {half_width:g} {hz:g}" pos="{x:g} {y:g} 0" '
            f'euler="0 0 {a:g}" rgba="{_rgba(color)}" density="500" {_SOLID}/>'
        )
    return _wrap("cup", "".join(geoms), _sites(-hz, hz, r))


def can_xml() -> str:
    """A red coke can: a cylinder with a silver lid band."""
    r, hz = CAN_RADIUS, CAN_HEIGHT / 2
    body = (
        f'<geom name="body" type="cylinder" size="{r} {hz}" rgba="{_rgba("red")}" density="400" {_SOLID}/>'
        f'<geom name="rim" type="cylinder" size="{r * 0.9:g} 0.003" pos="0 0 {hz:g}" '
        f'rgba="{_rgba("silver")}" group="1" contype="0" conaffinity="0"/>'
        f'<geom name="band" type="cylinder" size="{r + 0.0005:g} 0.008" pos="0 0 {hz * 0.3:g}" '
        f'rgba="{_rgba("white")}" group="1" contype="0" conaffinity="0"/>'
    )
    return _wrap("can", body, _sites(-hz, hz, r))


def button_xml(color: str) -> str:
    """A push button: a coloured cap on a spring slide joint in the hole of a grey frame (origin: its centre).

    The frame is four boxes around the hole, so the cap never touches it (a fixture's child body is not
    exempt from colliding with it: both are welded to the world).
    """
    bx, by, bz = BUTTON_BASE_HALF
    hole, cap_hz = BUTTON_HOLE, BUTTON_CAP_HALF
    cap_z = bz + BUTTON_CAP_RISE - cap_hz
    lo, hi = BUTTON_RANGE
    wx, wy = (bx - hole) / 2, (by - hole) / 2  # half widths of the frame walls
    frame = "".join(
        f'<geom name="base{i}" type="box" size="{sx:g} {sy:g} {bz}" pos="{px:g} {py:g} 0" '
        f'rgba="{_rgba("grey")}" {_SOLID}/>'
        for i, (sx, sy, px, py) in enumerate(
            [
                (wx, by, hole + wx, 0),
                (wx, by, -hole - wx, 0),
                (hole, wy, 0, hole + wy),
                (hole, wy, 0, -hole - wy),
            ]
        )
    )
    body = (
        frame + f'<body name="cap" pos="0 0 {cap_z:g}">'
        f'<joint name="press" type="slide" axis="0 0 1" range="{lo} {hi}" limited="true" '
        f'stiffness="{BUTTON_STIFFNESS}" damping="{BUTTON_DAMPING}" springref="0"/>'
        f'<geom name="cap" type="cylinder" size="{BUTTON_CAP_RADIUS} {cap_hz}" rgba="{_rgba(color)}" '
        f'density="300" {_SOLID}/>'
        "</body>"
    )
    return _wrap("button", body, _sites(-bz, bz + BUTTON_CAP_RISE, max(bx, by)))


def laptop_xml() -> str:
    """A laptop: a base and a lid on a y-axis hinge at the base's far (+x) edge; the lid closes toward -x.

    The lid is gravity-compensated: MuJoCo's dry friction is a soft constraint that lets a loaded hinge
    creep (a frictionloss of 0.15 N m let the open lid sag 0.05 rad in 50 steps), so without gravity on the
    lid it stays exactly where it was left, open or closed.
    """
    bx, by, bz = LAPTOP_HALF
    t = LAPTOP_LID_THICK
    body = (
        f'<geom name="base" type="box" size="{bx} {by} {bz}" rgba="{_rgba("dark")}" {_SOLID}/>'
        f'<geom name="keys" type="box" size="{bx * 0.7:g} {by * 0.85:g} 0.0005" '
        f'pos="{-bx * 0.15:g} 0 {bz:g}" '
        f'rgba="{_rgba("grey")}" group="1" contype="0" conaffinity="0"/>'
        f'<body name="lid" pos="{bx:g} 0 {bz + t:g}" gravcomp="1">'
        f'<joint name="hinge" type="hinge" axis="0 1 0" range="0 1.8" limited="true" '
        f'damping="{LAPTOP_DAMPING}" frictionloss="{LAPTOP_FRICTIONLOSS}"/>'
        f'<geom name="lid" type="box" size="{bx} {by} {t}" pos="{-bx:g} 0 0" rgba="{_rgba("silver")}" '
        f'density="500" {_SOLID}/>'
        f'<geom name="screen" type="box" size="{bx * 0.9:g} {by * 0.9:g} 0.0005" pos="{-bx:g} 0 {-t:g}" '
        'rgba="0.1 0.2 0.35 1" group="1" contype="0" conaffinity="0"/>'
        "</body>"
    )
    return _wrap("laptop", body, _sites(-bz, bz + 2 * bx, math.hypot(bx, by)))


def square_xml() -> str:
    """A flat yellow target square (visual only: objects slide over it without a bump)."""
    h = SQUARE_HALF
    body = (
        f'<geom name="pad" type="box" size="{h} {h} 0.0008" rgba="{_rgba("yellow")}" group="1" '
        'contype="0" conaffinity="0"/>'
    )
    return _wrap("square", body, _sites(-0.0008, 0.0008, h))


def plate_xml() -> str:
    """A flat white plate with a thin rim."""
    r, hz = PLATE_RADIUS, PLATE_HALF_HEIGHT
    body = (
        f'<geom name="dish" type="cylinder" size="{r} {hz}" rgba="{_rgba("white")}" {_SOLID}/>'
        f'<geom name="ring" type="cylinder" size="{r + 0.001:g} {hz * 0.6:g}" rgba="{_rgba("grey")}" '
        'group="1" contype="0" conaffinity="0"/>'
    )
    return _wrap("plate", body, _sites(-hz, hz, r))


_TMP: Path | None = None


def _xml_file(text: str, stem: str) -> str:
    global _TMP
    if _TMP is None:
        _TMP = Path(tempfile.mkdtemp(prefix="dcvla_tabletop_"))
    path = _TMP / f"{stem}.xml"
    path.write_text(text)
    return str(path)


SPECS: dict[str, ObjectSpec] = {
    spec.name: spec
    for spec in [
        *(ObjectSpec(f"{c}_block", "block", c, False, 0.035) for c in ("blue", "green", "red", "yellow")),
        *(ObjectSpec(f"{c}_cup", "cup", c, False, 0.04) for c in ("orange", "green", "blue")),
        ObjectSpec("coke", "can", "red", False, 0.038),
        ObjectSpec("pink_button", "button", "pink", True, 0.05),
        ObjectSpec("blue_button", "button", "blue", True, 0.05),
        ObjectSpec("laptop", "laptop", "dark", True, 0.11),
        ObjectSpec("target_square", "square", "yellow", True, 0.065),
        ObjectSpec("plate", "plate", "white", True, 0.07),
    ]
}


def make_object(name: str) -> MujocoXMLObject:
    """Build the robosuite object ``name`` (a key of :data:`SPECS`); the one function needing robosuite."""
    import_robosuite()
    from robosuite.models.objects import MujocoXMLObject

    if name not in SPECS:
        raise KeyError(f"unknown tabletop object {name!r}; known: {sorted(SPECS)}")
    spec = SPECS[name]
    xml = {
        "block": lambda: block_xml(spec.color),
        "cup": lambda: cup_xml(spec.color),
        "can": can_xml,
        "button": lambda: button_xml(spec.color),
        "laptop": laptop_xml,
        "square": square_xml,
        "plate": plate_xml,
    }[spec.kind]()
    joints = None if spec.fixture else [{"type": "free", "damping": "0.0005"}]
    return MujocoXMLObject(_xml_file(xml, name), name=name, joints=joints, obj_type="all")
