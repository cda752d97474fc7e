"""Scripted experts: executors that turn a task's waypoint plan (plans.py) into Panda or GR1 actions.

Both executors steer the end effector with action = clip(15 * (target - eef), +-1) and hold an orientation
with clip(2 * axis-angle error, +-1) (``shared/reference/stack.md``). The Panda holds its reset orientation
(gripper pointing down) and its grip site is the plan's working point. The GR1 (GR1ArmsOnly, BASIC
controller) uses the measured recipes: for grasps its reset hand orientation rolled -45 deg about x, hand
open [-1, -1, -1, -1, -1, +1] (thumb pre-rotated) then all +1, and a grip site offset (-0.065, -(0.013 + r),
+0.02) from the object centre (r: the object's half width; 0.035 for the 4.4 cm cube); for presses and
pushes a closed fist palm down, with a calibrated offset from the grip site to the knuckles that touch.

``dcvla benchmark experts tabletop --seeds 20`` measures every expert's success rate (``expert_table.py``).
"""

from __future__ import annotations

from framework.benchmarks.tabletop import import_robosuite

import_robosuite()  # before robosuite's own imports below: the GL backend, quiet logs, a clear error

import time
from typing import Any

import numpy as np
from robosuite.utils import transform_utils as T

from framework.benchmarks.tabletop.env import GRIP_SITE, TabletopEnv
from framework.benchmarks.tabletop.plans import Phase, make_plan

POS_GAIN = 15.0  # position action per metre of error
ORI_GAIN = 2.0  # orientation action per radian of error
GR1_GRASP_OFFSET = (-0.065, -0.013, 0.02)  # grip site - object centre for a GR1 side grasp (y less r)
GR1_FIST_OFFSET = (-0.061, -0.016, 0.097)  # grip site - touching point (thumb link) of the palm-down fist
HELD_WITHIN = 0.04  # a held object this close to the working point is steered itself (else the hand is)
GR1_OPEN = (-1.0, -1.0, -1.0, -1.0, -1.0, 1.0)  # GR1 hand open, thumb yaw pre-rotated
GR1_CLOSED = (1.0,) * 6  # GR1 hand closed


def _rot_x(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])


def _axis_angle(rot: np.ndarray) -> np.ndarray:
    return T.quat2axisangle(T.mat2quat(rot))


class Expert:
    """Follows a task plan with one robot's executor; ``act`` gives the next action, ``done`` the end."""

    early_advance = True  # end a phase once within its tolerance (else always run its full budget)

    def __init__(self, env: TabletopEnv) -> None:
        self.env = env
        self.sim = env.scene.sim
        self.plan: list[Phase] = make_plan(env.spec_task.name, env.scene)
        self.index = 0  # current phase
        self.count = 0  # steps spent in it
        site = self.sim.model.site_name2id(GRIP_SITE)
        self._site = site
        self.rot0 = self.sim.data.site_xmat[site].reshape(3, 3).copy()
        bid = self.sim.model.body_name2id(env.scene.robots[0].robot_model.root_body)
        self.base_rot = self.sim.data.body_xmat[bid].reshape(3, 3).copy()
        self.action_dim = env.action_space.shape[0]
        self._anchor: np.ndarray | None = None  # working point at the start of a relative phase

    @property
    def done(self) -> bool:
        """All phases finished."""
        return self.index >= len(self.plan)

    @property
    def phase(self) -> Phase:
        """The current phase (the last one once done)."""
        return self.plan[min(self.index, len(self.plan) - 1)]

    # embodiment hooks
    def offset(self, phase: Phase) -> np.ndarray:
        """End-effector target minus working point."""
        return np.zeros(3)

    def orientation(self, phase: Phase) -> np.ndarray:
        """World rotation the end effector should hold."""
        return self.rot0

    def compose(self, move: np.ndarray, turn: np.ndarray, closed: bool) -> np.ndarray:
        """The robot's action from a position and an orientation command."""
        return np.concatenate([move, turn, [1.0 if closed else -1.0]])

    def working_target(self, phase: Phase) -> np.ndarray:
        """The phase's target for the working point (steered live for pushes)."""
        if phase.push is None:
            return np.array(phase.point)
        p = phase.push
        obj = np.array(self.env.scene.object_pose(p.obj)[:3])
        goal = np.array([*p.goal, obj[2]])
        d = goal - obj
        d[2] = 0.0
        dist = np.linalg.norm(d)
        d = d / max(dist, 1e-6)
        start = np.array(next(q.point for q in self.plan if not q.relative))
        line = np.array([*p.goal, 0.0]) - np.array([start[0], start[1], 0.0])
        line /= max(np.linalg.norm(line), 1e-6)
        rel = obj - goal
        rel[2] = 0.0
        lateral = rel - np.dot(rel, line) * line
        aim = obj + p.lead * line - p.gain * lateral
        return np.array([aim[0], aim[1], p.height])

    def working_point(self, phase: Phase) -> np.ndarray:
        """Where the working point is now (the end effector less :meth:`offset`)."""
        return self.sim.data.site_xpos[self._site] - self.offset(phase)

    def eef_target(self, phase: Phase) -> np.ndarray:
        """Where the end effector should go in ``phase``."""
        eef = self.sim.data.site_xpos[self._site].copy()
        if phase.relative:
            if self._anchor is None:
                self._anchor = eef - self.offset(phase)
                if phase.rise_to is not None:
                    self._anchor[2] = max(self._anchor[2], phase.rise_to)
            return self._anchor + np.array(phase.point) + self.offset(phase)
        return self.working_target(phase) + self.offset(phase)

    def act(self, obs: Any = None) -> np.ndarray:
        """The next action (holds still once the plan is done)."""
        phase = self.phase
        err = self.eef_target(phase) - self.sim.data.site_xpos[self._site]
        if phase.holds is not None:
            held = np.array(self.env.scene.object_pose(phase.holds)[:3])
            if np.linalg.norm(self.working_point(phase) - held) < HELD_WITHIN:
                err = np.array(phase.point) - held  # steer the object: the hand may hold it off-centre
        move = np.clip(POS_GAIN * err, -1.0, 1.0)
        rot = self.sim.data.site_xmat[self._site].reshape(3, 3)
        turn = np.clip(ORI_GAIN * (self.base_rot.T @ _axis_angle(self.orientation(phase) @ rot.T)), -1.0, 1.0)
        action = self.compose(move, turn, phase.closed)
        if not self.done:
            self.count += 1
            finished = self.count >= phase.steps
            if phase.push is not None:
                obj = np.array(self.env.scene.object_pose(phase.push.obj)[:2])
                finished |= bool(np.linalg.norm(obj - np.array(phase.push.goal)) < phase.push.done_within)
            elif phase.tol > 0 and self.count >= 3 and self.early_advance:
                finished |= bool(np.linalg.norm(err) < phase.tol)
            if finished:
                self.index += 1
                self.count = 0
                self._anchor = None
        return action.astype(np.float32)


class PandaExpert(Expert):
    """Panda (or another single arm with a parallel gripper): grip site = working point, pointing down."""


class GR1Expert(Expert):
    """GR1ArmsOnly with the BASIC controller: right arm and hand, the stack.md recipes.

    Phases run their full step budgets (the recipe's fixed durations): ending an approach on tolerance let
    the hand descend while it still moved sideways and sweep the object away.
    """

    early_advance = False

    def offset(self, phase: Phase) -> np.ndarray:
        """Side-grasp offset (grasp) or fist offset (press / push)."""
        if phase.mode == "grasp":
            x, y, z = GR1_GRASP_OFFSET
            return np.array([x, y - phase.radius, z])
        return np.array(GR1_FIST_OFFSET)

    def orientation(self, phase: Phase) -> np.ndarray:
        """Reset orientation rolled about x: -45 deg (grasp: palm to the object), -90 deg (fist palm down)."""
        return _rot_x(-45.0 if phase.mode == "grasp" else -90.0) @ self.rot0

    def compose(self, move: np.ndarray, turn: np.ndarray, closed: bool) -> np.ndarray:
        """24-D: right arm 0:6, left arm 6:12 (still), right hand 12:18, left hand 18:24 (open)."""
        hand = GR1_CLOSED if (closed or self.phase.mode == "fist") else GR1_OPEN
        action = np.zeros(self.action_dim)
        action[0:3], action[3:6], action[12:18] = move, turn, hand
        action[18:24] = -1.0
        return action


def make_expert(env: TabletopEnv) -> Expert:
    """The expert for ``env``'s robot and task, planned from its current (just reset) state."""
    return GR1Expert(env) if env.robot == "gr1" else PandaExpert(env)


def run_expert(
    env: TabletopEnv, seed: int, max_steps: int | None = None, perturb: float = 0.0
) -> dict[str, Any]:
    """One expert episode from ``seed``: ``{success, steps, seconds, phases_done}``.

    Args:
        env: The environment (any robot; cameras are rendered if it has them).
        seed: Its reset seed (the object layout).
        max_steps: Step limit (default: the task's).
        perturb: Scale of a uniform perturbation of the initial positions
            (:meth:`TabletopEnv.perturb_positions`; 0: none), drawn from ``seed``.
    """
    start = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    if perturb > 0:
        env.perturb_positions(perturb, np.random.default_rng([seed, 7]))
    expert = make_expert(env)
    limit = max_steps or env.spec_task.max_steps
    success, steps = False, 0
    while steps < limit:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        steps += 1
        success = bool(info["success"])
        if terminated or truncated or (expert.done and not success):
            break
    return {
        "success": success,
        "steps": steps,
        "seconds": time.perf_counter() - start,
        "phases_done": expert.index,
    }
