"""The procedural synthetic dataset: a real LeRobot v3.0 dataset of a scripted tabletop, with paired demos.

:func:`write_synthetic_dataset` writes, from :class:`~framework.data.synthetic.config.SyntheticDataConfig`:

- at ``root``: ``num_tasks * episodes_per_task`` episodes of a Panda-like gripper (robot_type ``"panda"``),
  episode ``e`` doing task ``e // episodes_per_task``; lengths drawn in ``[min_length, max_length]``;
- at ``demo_root`` (optional): one demonstration per robot episode by a humanoid hand (robot_type
  ``"gr1_humanoid"``): same task, instruction and initial object layout, drawn differently (a bigger
  skin-coloured hand, an arm from a shoulder), 1.3-1.5x longer, with its own state/action spaces, and
  ``meta/pairing.json`` = ``{"paired_with": root.name, "pairs": [[demo_episode, robot_episode], ...]}``.

Both datasets have cameras ``observation.images.{front,side}`` (static) and ``observation.images.wrist``,
``observation.eef_pos`` (world frame, metres), ``observation.state`` and ``action``; the robot dataset also
has the trace labels ``observation.trace.{front,side}`` and ``observation.trace_valid.{front,side}``
(:mod:`framework.data.traces`, projected from the stored ``observation.eef_pos``), plus
``meta/cameras.json`` (calibration, see :meth:`~framework.data.synthetic.world.Camera.to_json`) and
``meta/scene.json`` (each episode's task kind and objects). The end effector follows a waypoint plan per
task (approach, descend, close, lift, ...); objects follow it when grasped or pushed. Lift and home
heights vary, so the end effector leaves the static views in some frames. Everything is a deterministic
function of ``config.seed``.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from framework.data.synthetic.config import SyntheticDataConfig
from framework.data.synthetic.world import COLORS, Camera, Embodiment, Renderer, SceneObject, make_cameras
from framework.data.traces import compute_traces, parse_calibration, static_cameras, trace_features
from framework.data.video import SVTAV1_MIN_WIDTH
from framework.data.writer import LeRobotV3Writer

PANDA = Embodiment("panda", 0.022, (45, 45, 52), (200, 200, 210), (225, 225, 230), 0.03, (-0.55, 0.0, 0.35))
GR1 = Embodiment(
    "gr1_humanoid", 0.04, (226, 178, 140), (196, 140, 105), (90, 110, 150), 0.06, (-0.45, -0.22, 0.55)
)
TASK_KINDS = ("pick", "push_left", "press", "stack", "push_right")  # cycled through as tasks are made
_TEMPLATES = {
    "pick": "pick the {0} block and lift it",
    "push_left": "push the {0} block to the left",
    "push_right": "push the {0} block to the right",
    "press": "press the {0} button",
    "stack": "stack the {0} block on the {1} block",
}
_BLOCK, _BUTTON = 0.05, 0.06  # block edge, button diameter (m)


@dataclass(frozen=True)
class Task:
    """One instruction and the objects it names."""

    kind: str  # a TASK_KINDS entry
    colors: tuple[str, ...]  # colours of the named objects (target first)

    @property
    def instruction(self) -> str:
        """The natural-language instruction."""
        return _TEMPLATES[self.kind].format(*self.colors)


def make_tasks(num_tasks: int, rng: np.random.Generator) -> list[Task]:
    """Distinct tasks, cycling through the task kinds with random colours."""
    tasks: list[Task] = []
    colors = list(COLORS)
    while len(tasks) < num_tasks:
        kind = TASK_KINDS[len(tasks) % len(TASK_KINDS)]
        picked = tuple(rng.choice(colors, size=2 if kind == "stack" else 1, replace=False).tolist())
        task = Task(kind, picked)
        if task not in tasks:
            tasks.append(task)
    return tasks


def make_layout(task: Task, rng: np.random.Generator) -> tuple[list[SceneObject], np.ndarray]:
    """3-5 objects (the named ones first) at random non-overlapping table positions.

    Returns:
        The objects and their centres (num_objects, 3).
    """
    kind = "button" if task.kind == "press" else "block"
    objects = [
        SceneObject(
            f"{c} {kind}",
            kind,
            c,
            _BUTTON if kind == "button" else _BLOCK,
            0.015 if kind == "button" else _BLOCK,
        )
        for c in task.colors
    ]
    for _ in range(int(rng.integers(3, 6)) - len(objects)):
        while True:
            k = "block" if rng.random() < 0.6 else "button"
            c = str(rng.choice(list(COLORS)))
            if all((o.kind, o.color) != (k, c) for o in objects):
                break
        objects.append(
            SceneObject(
                f"{c} {k}", k, c, _BLOCK if k == "block" else _BUTTON, _BLOCK if k == "block" else 0.015
            )
        )
    positions: list[np.ndarray] = []
    for obj in objects:
        for _ in range(1000):
            xy = np.array([rng.uniform(-0.18, 0.18), rng.uniform(-0.2, 0.2)])
            if all(np.linalg.norm(xy - p[:2]) > 0.1 for p in positions):
                break
        positions.append(np.array([xy[0], xy[1], obj.height / 2]))
    return objects, np.stack(positions)


def make_plan(
    task: Task, positions: np.ndarray, lift: float, demo: bool
) -> list[tuple[np.ndarray, bool, float]]:
    """The waypoint plan of a task: ``(target eef position, gripper closed, relative duration)`` each.

    Args:
        task: The task.
        positions: Initial object centres (num_objects, 3); the named objects come first.
        lift: Height of lifts and retreats above the table, metres.
        demo: Plan for the humanoid hand (higher grasp point, slower approach).
    """
    grasp = 0.045 if demo else 0.03  # eef height when grasping a block
    slow = 1.6 if demo else 1.0  # the demonstrator approaches more slowly
    target = positions[0]
    above = np.array([target[0], target[1], lift])

    def at(xy: np.ndarray, z: float) -> np.ndarray:
        return np.array([xy[0], xy[1], z])

    if task.kind == "press":
        return [
            (above, True, 3 * slow),
            (at(target, 0.02), True, 2),
            (at(target, 0.02), True, 1),
            (above, True, 2),
        ]
    if task.kind in ("push_left", "push_right"):
        sign = 1.0 if task.kind == "push_left" else -1.0
        start = target[:2] - np.array([0.0, sign * 0.08])
        end = target[:2] + np.array([0.0, sign * 0.16])
        return [
            (at(start, 0.1), True, 3 * slow),
            (at(start, 0.03), True, 1.5),
            (at(end, 0.03), True, 3),
            (at(end, lift), True, 2),
        ]
    plan = [
        (above, False, 3 * slow),
        (at(target, grasp), False, 2),
        (at(target, grasp), True, 1),
        (above, True, 2),
    ]
    if task.kind == "pick":
        return [*plan, (above, True, 1)]
    base = positions[1]
    over = np.array([base[0], base[1], lift])
    return [
        *plan,
        (over, True, 2.5),
        (at(base, _BLOCK + grasp), True, 2),
        (at(base, _BLOCK + grasp), False, 1),
        (over, False, 2),
    ]


def simulate(
    plan: list[tuple[np.ndarray, bool, float]],
    home: np.ndarray,
    length: int,
    objects: list[SceneObject],
    positions: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Roll the plan out over ``length`` frames with eased motion, grasping and pushing.

    Returns:
        eef positions (L, 3), gripper opening in [0, 1] (L,), closed command (L,) bool, object centres
        (L, num_objects, 3).
    """
    weights = np.array([w for _, _, w in plan])
    steps = np.floor(weights / weights.sum() * (length - 1)).astype(int)
    steps[np.argsort(-(weights / weights.sum() * (length - 1) - steps))[: length - 1 - steps.sum()]] += 1
    eef, closed = [np.asarray(home, np.float64)], [False]
    previous = np.asarray(home, np.float64)
    for (target, shut, _), n in zip(plan, steps, strict=True):
        for s in np.arange(1, n + 1) / max(n, 1):
            ease = s * s * (3 - 2 * s)
            eef.append(previous + (target - previous) * ease)
            closed.append(shut)
        previous = target
    eef_arr, closed_arr = np.stack(eef), np.array(closed)
    opening = np.empty(length)
    objs = np.empty((length, len(objects), 3))
    current, held, value = positions.copy(), None, 1.0
    for t in range(length):
        value = float(np.clip(value + (-0.34 if closed_arr[t] else 0.34), 0.0, 1.0))
        opening[t] = value
        p = eef_arr[t]
        if closed_arr[t] and held is None:
            for k, obj in enumerate(objects):
                near = np.abs(current[k] - p)
                if (
                    obj.kind == "block"
                    and near[0] < 0.02
                    and near[1] < 0.02
                    and near[2] < 0.04
                    and value < 0.5
                ):
                    held = (k, current[k] - p)
        if held is not None and not closed_arr[t]:
            k = held[0]
            below = [
                current[j][2] + objects[j].height / 2
                for j in range(len(objects))
                if j != k and np.all(np.abs(current[j][:2] - current[k][:2]) < 0.03)
            ]
            current[k][2] = max(below, default=0.0) + objects[k].height / 2
            held = None
        if held is not None:
            current[held[0]] = p + held[1]
        for k, obj in enumerate(objects):  # pushing: a closed, empty gripper shoves blocks out of its way
            if held is not None or not closed_arr[t] or obj.kind != "block" or p[2] > obj.height + 0.02:
                continue
            d = current[k][:2] - p[:2]
            reach = obj.size / 2 + 0.02
            if np.all(np.abs(d) < reach) and np.abs(d).max() > 0.015:  # (centred under it: being grasped)
                axis = int(np.argmax(np.abs(d)))
                current[k][axis] = p[axis] + np.sign(d[axis] or 1.0) * reach
        objs[t] = current
    return eef_arr, opening, closed_arr, objs


def _robot_arrays(
    eef: np.ndarray, opening: np.ndarray, closed: np.ndarray, demo: bool
) -> dict[str, np.ndarray]:
    length = len(eef)
    axis_angle = np.tile([np.pi / 2, 0.0, 0.0] if demo else [np.pi, 0.0, 0.0], (length, 1))
    delta = np.diff(eef, axis=0, append=eef[-1:])
    dpos = np.clip(delta / 0.05, -1.0, 1.0)
    command = np.where(np.append(closed[1:], closed[-1]), 1.0, -1.0)
    if demo:  # six Fourier-hand joints (pinky, ring, middle, index, thumb bend, thumb yaw)
        hand = np.outer(1.0 - opening, [1.4, 1.4, 1.4, 1.4, 1.0, 0.6])
        state = np.concatenate([eef, axis_angle, hand], axis=1)
        action = np.concatenate([dpos, np.zeros((length, 3)), np.outer(command, np.ones(6))], axis=1)
    else:
        fingers = np.stack([0.04 * opening, -0.04 * opening], axis=1)
        state = np.concatenate([eef, axis_angle, fingers], axis=1)
        action = np.concatenate([dpos, np.zeros((length, 3)), command[:, None]], axis=1)
    return {"observation.state": state, "action": action, "observation.eef_pos": eef}


def _features(size: int, demo: bool) -> dict[str, dict]:
    cams = {
        k: {"dtype": "video", "shape": [size, size, 3], "names": ["height", "width", "channels"]}
        for k in make_cameras(size)
    }
    pos = ["x", "y", "z"]
    if demo:
        hand = ["pinky", "ring", "middle", "index", "thumb_bend", "thumb_yaw"]
        state = (
            [f"hand_pos_{a}" for a in pos]
            + [f"hand_axis_angle_{a}" for a in pos]
            + [f"hand_{h}" for h in hand]
        )
        action = [f"dpos_{a}" for a in pos] + [f"drot_{a}" for a in pos] + [f"hand_{h}_target" for h in hand]
    else:
        state = (
            [f"eef_pos_{a}" for a in pos]
            + [f"eef_axis_angle_{a}" for a in pos]
            + ["gripper_qpos_left", "gripper_qpos_right"]
        )
        action = [f"dpos_{a}" for a in pos] + [f"drot_{a}" for a in pos] + ["gripper"]
    traces = (
        {}
        if demo
        else trace_features(static_cameras({k: c.to_json() for k, c in make_cameras(size).items()}))
    )
    return {
        **cams,
        "observation.state": {"dtype": "float32", "shape": [len(state)], "names": state},
        "observation.eef_pos": {"dtype": "float32", "shape": [3], "names": pos},
        **traces,
        "action": {"dtype": "float32", "shape": [len(action)], "names": action},
    }


def _trace_columns(eef: np.ndarray, cameras: dict[str, Camera]) -> dict[str, np.ndarray]:
    """The trace columns of the static cameras, projected from the stored (float32) eef positions (L, 3)."""
    calibration = parse_calibration({k: c.to_json() for k, c in cameras.items()}, "synthetic cameras")
    return compute_traces(eef.astype(np.float32), calibration)


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that determines one generated episode."""

    task: Task  # what is done
    objects: tuple[SceneObject, ...]  # the objects on the table (named ones first)
    positions: np.ndarray  # (num_objects, 3) initial object centres, world frame
    plan: tuple[tuple[np.ndarray, bool, float], ...]  # waypoints, see make_plan
    home: np.ndarray  # (3,) initial end-effector position
    length: int  # frames

    def rollout(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:func:`simulate` this episode: eef (L, 3), opening (L,), closed (L,), objects (L, N, 3)."""
        return simulate(list(self.plan), self.home, self.length, list(self.objects), self.positions)


def plan_episodes(config: SyntheticDataConfig) -> tuple[list[EpisodeSpec], list[EpisodeSpec]]:
    """The robot episodes and their paired demos (same task, instruction and initial layout).

    Args:
        config: Sizes, lengths and seed.

    Returns:
        Robot episodes (task-major order) and demos, pairwise aligned (demo i pairs with robot episode i).
    """
    rng = np.random.default_rng(config.seed)
    robot: list[EpisodeSpec] = []
    demos: list[EpisodeSpec] = []
    for task in make_tasks(config.num_tasks, rng):
        for _ in range(config.episodes_per_task):
            objects, positions = make_layout(task, rng)
            length = int(rng.integers(config.min_length, config.max_length + 1))
            lift = float(rng.uniform(0.15, 0.42))
            home = np.array([rng.uniform(-0.3, -0.2), rng.uniform(-0.1, 0.1), rng.uniform(0.25, 0.45)])
            plan = tuple(make_plan(task, positions, lift, demo=False))
            robot.append(EpisodeSpec(task, tuple(objects), positions, plan, home, length))
            demo_home = np.array(
                [rng.uniform(-0.32, -0.25), rng.uniform(-0.28, -0.18), rng.uniform(0.3, 0.4)]
            )
            demo_length = round(length * rng.uniform(1.3, 1.5))
            demo_plan = tuple(make_plan(task, positions, lift * 0.9, demo=True))
            demos.append(EpisodeSpec(task, tuple(objects), positions, demo_plan, demo_home, demo_length))
    return robot, demos


def _write(
    root: Path, config: SyntheticDataConfig, episodes: list[EpisodeSpec], demo: bool, vcodec: str, extra: dict
) -> None:
    size = config.image_size
    cameras = make_cameras(size)
    renderers = {k: Renderer(c) for k, c in cameras.items()}
    body = GR1 if demo else PANDA
    with LeRobotV3Writer(
        root, config.fps, _features(size, demo), body.name, use_videos=config.use_videos, vcodec=vcodec
    ) as writer:
        for ep in episodes:
            eef, opening, closed, objs = ep.rollout()
            objects = list(ep.objects)
            frames: dict[str, np.ndarray] = dict(_robot_arrays(eef, opening, closed, demo))
            if not demo:
                frames.update(_trace_columns(eef, cameras))
            for key, renderer in renderers.items():
                frames[key] = np.stack(
                    [renderer.render(eef[t], opening[t], objects, objs[t], body) for t in range(len(eef))]
                )
            writer.add_episode(frames, ep.task.instruction)
        writer.write_meta_json("cameras.json", {k: c.to_json() for k, c in cameras.items()})
        scene = [
            {
                "episode_index": i,
                "task": ep.task.instruction,
                "task_kind": ep.task.kind,
                "objects": [
                    {"name": o.name, "kind": o.kind, "color": o.color, "size": o.size, "position": p.tolist()}
                    for o, p in zip(ep.objects, ep.positions, strict=True)
                ],
            }
            for i, ep in enumerate(episodes)
        ]
        writer.write_meta_json("scene.json", {"generator": config.model_dump(), "episodes": scene})
        for name, data in extra.items():
            writer.write_meta_json(name, data)


def write_synthetic_dataset(
    root: Path, config: SyntheticDataConfig, demo_root: Path | None = None, vcodec: str = "libsvtav1"
) -> None:
    """Write the synthetic robot dataset at ``root`` and, if asked, its paired demos at ``demo_root``.

    Args:
        root: Directory of the robot dataset (must not exist).
        config: Sizes, lengths, fps, storage and seed.
        demo_root: Directory of the paired humanoid demonstrations (None: no demos).
        vcodec: Video codec when ``config.use_videos`` (``"libsvtav1"`` or ``"h264"``); images narrower
            than 26 px are always encoded with h264 (SVT-AV1 cannot encode them).
    """
    root = Path(root)
    if config.use_videos and vcodec in ("libsvtav1", "av1") and config.image_size < SVTAV1_MIN_WIDTH:
        vcodec = "h264"  # SVT-AV1 cannot encode such narrow frames
    robot, demos = plan_episodes(config)
    _write(root, config, robot, demo=False, vcodec=vcodec, extra={})
    if demo_root is not None:
        pairing = {"paired_with": root.name, "pairs": [[i, i] for i in range(len(demos))]}
        try:
            _write(Path(demo_root), config, demos, demo=True, vcodec=vcodec, extra={"pairing.json": pairing})
        except BaseException:
            shutil.rmtree(root, ignore_errors=True)  # no robot dataset without its demos
            raise
