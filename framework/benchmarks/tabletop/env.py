"""``TabletopEnv``: one tabletop task as a gymnasium environment around a robosuite :class:`TabletopScene`.

Our own ``gymnasium.Env`` (robosuite's ``GymWrapper`` fails ``check_env``): float32 state, uint8 images in
the standard orientation (robosuite renders upside down; every image and segmentation is flipped here),
seeded resets (one seed gives one object layout for every robot), reward 1 on success, termination on
success, truncation at the task's step limit. Extra methods give what data generation needs: object state
copy between robots, end-effector positions, camera calibrations in the OpenCV convention of the stored
(flipped) images, segmentation in geom ids.
"""

from __future__ import annotations

from framework.benchmarks.tabletop import import_robosuite

import_robosuite()  # before robosuite's own imports below: quiet logs, a clear error when it is missing

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from robosuite.controllers import load_composite_controller_config

from framework.benchmarks.tabletop.cameras import calibrations
from framework.benchmarks.tabletop.objects import SPECS
from framework.benchmarks.tabletop.scene import TabletopScene
from framework.benchmarks.tabletop.tasks import TaskSpec, get_task
from framework.data.traces import CameraCalibration

ROBOTS = {  # our robot name -> robosuite robot name
    "panda": "Panda",
    "gr1": "GR1ArmsOnly",
    "sawyer": "Sawyer",
    "ur5e": "UR5e",
    "kinova3": "Kinova3",
    "iiwa": "IIWA",
}
WRIST_CAMERAS = {"GR1ArmsOnly": "robot0_eye_in_right_hand"}  # others: robot0_eye_in_hand
GRIP_SITE = "gripper0_right_grip_site"  # end-effector site of every robot here (Panda grip site, GR1 right)
GRIPPER_PREFIX = "gripper0_right_"  # geom-name prefix of the gripper / right hand
CONTROL_FREQ = 20  # control steps per second
STATE_BOUND = 10.0  # bound of the state space (positions in m, quaternions, finger joints in rad)


class TabletopEnv(gym.Env):
    """A tabletop task for one robot.

    Args:
        task: Task name (a key of ``tasks.TASKS``).
        robot: "panda" (7-D OSC pose action), "gr1" (GR1ArmsOnly with the BASIC controller, 24-D) or a
            substitute arm ("sawyer", "ur5e", "kinova3", "iiwa").
        cameras: Any of "front", "side", "wrist"; ``()`` renders nothing (physics speed).
        image_size: Side (or (height, width)) of every image.
        segmentation: Also return per-camera geom-id segmentations under ``obs["segmentation"]``.
        visual_randomization: Re-colour table, floor, walls and lights from the reset seed (same physics).
        render_mode: None or "rgb_array" (the first camera, or "front" when there are none).
        privileged_state: A debugging switch: append every object's position and articulated joint
            positions (:meth:`object_vector`) to ``state``, so that a policy need not see the scene to know
            where things are (tells a vision failure from a control failure).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": CONTROL_FREQ}

    def __init__(
        self,
        task: str,
        robot: str = "panda",
        cameras: Sequence[str] = ("front", "side", "wrist"),
        image_size: int | tuple[int, int] = 128,
        segmentation: bool = False,
        visual_randomization: bool = False,
        render_mode: str | None = None,
        privileged_state: bool = False,
    ) -> None:
        if robot not in ROBOTS:
            raise ValueError(f"unknown robot {robot!r}; known: {sorted(ROBOTS)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        unknown = set(cameras) - {"front", "side", "wrist"}
        if unknown:
            raise ValueError(f"unknown cameras {sorted(unknown)}; known: front, side, wrist")
        self.spec_task: TaskSpec = get_task(task)
        self.robot = robot
        self.robot_name = ROBOTS[robot]
        self.cameras = tuple(cameras)
        self.height, self.width = (
            (image_size, image_size) if isinstance(image_size, int) else tuple(image_size)
        )
        self.segmentation_obs = segmentation
        self.visual_randomization = visual_randomization
        self.render_mode = render_mode
        self.privileged_state = privileged_state
        self.sim_cameras = {
            "front": "front",
            "side": "side",
            "wrist": WRIST_CAMERAS.get(self.robot_name, "robot0_eye_in_hand"),
        }
        rendering = bool(self.cameras) or render_mode is not None
        self.scene = TabletopScene(
            self.robot_name,
            self.spec_task.placements,
            controller_configs=load_composite_controller_config(controller="BASIC", robot=self.robot_name),
            has_renderer=False,
            has_offscreen_renderer=rendering,
            use_camera_obs=False,  # we render after the step ourselves, see _render
            camera_names=[self.sim_cameras[c] for c in self.cameras] or None,
            camera_heights=self.height,
            camera_widths=self.width,
            control_freq=CONTROL_FREQ,
            horizon=10**9,
            ignore_done=True,
            hard_reset=False,
        )
        self._prefix = (
            "robot0_right_" if "robot0_right_eef_pos" in self.scene.observation_spec() else "robot0_"
        )
        self._visual_defaults = self._visual_state()
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.scene.action_dim,), dtype=np.float32)
        state_dim = self._state(self.scene._get_observations(force_update=True)).shape[0]
        obs_spaces: dict[str, spaces.Space] = {
            "state": spaces.Box(-STATE_BOUND, STATE_BOUND, shape=(state_dim,), dtype=np.float32)
        }
        if self.cameras:
            image = spaces.Box(0, 255, shape=(self.height, self.width, 3), dtype=np.uint8)
            obs_spaces["images"] = spaces.Dict({c: image for c in self.cameras})
        if segmentation and self.cameras:
            seg = spaces.Box(-1, np.iinfo(np.int32).max, shape=(self.height, self.width), dtype=np.int32)
            obs_spaces["segmentation"] = spaces.Dict({c: seg for c in self.cameras})
        self.observation_space = spaces.Dict(obs_spaces)
        self._steps = 0
        self._raw: dict[str, np.ndarray] = {}

    # --- gymnasium API ----------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Reset to the layout of ``seed`` (drawn from the env's generator when None).

        Options: ``{"object_state": dict}`` starts from another env's :meth:`object_state` instead.
        """
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(2**31 - 1))
        self.scene.layout_rng = np.random.default_rng(seed)
        self.scene.rng = np.random.default_rng([seed, 1])  # robosuite's robot initialisation noise
        self._raw = self.scene.reset()
        if self.visual_randomization:
            self._randomize_visuals(np.random.default_rng([seed, 2]))
        if options and options.get("object_state") is not None:
            self.set_object_state(options["object_state"])
        self._steps = 0
        return self._obs(), {"success": self.success(), "seed": seed}

    def step(
        self, action: np.ndarray, *, render: bool = True
    ) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """One control step: ``(obs, reward, terminated, truncated, info)``.

        ``render=False`` leaves the camera images (and segmentations) out of ``obs`` (the state only):
        rendering does not touch the physics, so a caller that needs images only every few steps (a policy
        executing action chunks) skips most of the rendering cost.
        """
        action = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        self._raw, _, _, _ = self.scene.step(action)
        self._steps += 1
        success = self.success()
        truncated = self._steps >= self.spec_task.max_steps and not success
        obs = self._obs() if render else {"state": self._state(self._raw)}
        return obs, float(success), success, truncated, {"success": success, "steps": self._steps}

    def _activate_gl(self) -> None:
        """Make this env's GL context current; ``_render`` and ``segmentation`` call it before drawing.

        robosuite makes a render context current only when it is created, so with several envs in one
        process (data generation, evaluation workers) the newest context would render every env's
        cameras, with another scene's textures. Measured: without this, a Panda episode rendered after a
        GR1 env was created differed in 92-99 % of its pixels from the same episode rendered alone.
        """
        context = getattr(self.scene.sim, "_render_context_offscreen", None)
        if context is not None:
            context.gl_ctx.make_current()

    def render(self) -> np.ndarray | None:
        """The first camera's upright image (``render_mode="rgb_array"``), else None."""
        if self.render_mode != "rgb_array":
            return None
        return self._render(self.cameras[0] if self.cameras else "front")

    def _render(self, camera: str) -> np.ndarray:
        """``camera``'s upright (H, W, 3) uint8 image of the current state.

        Rendered here rather than by robosuite's camera observables: those sample at the first physics
        substep of a control step (the image lagged the state by one step) and keep a sampling timer and
        flag across resets, so an episode's images depended on what the env had run before.
        """
        self._activate_gl()
        image = self.scene.sim.render(self.width, self.height, camera_name=self.sim_cameras[camera])
        return np.ascontiguousarray(image[::-1])

    def close(self) -> None:
        """Free the simulator and its render context."""
        self.scene.close()

    # --- observations -----------------------------------------------------------------------------

    def _state(self, raw: dict[str, np.ndarray]) -> np.ndarray:
        p = self._prefix
        parts = [raw[f"{p}eef_pos"], raw[f"{p}eef_quat"], raw[f"{p}gripper_qpos"]]
        if self.privileged_state:
            parts.append(self.object_vector())
        return np.concatenate(parts).astype(np.float32)

    def object_vector(self) -> np.ndarray:
        """Privileged object state (D,), object by object in name order.

        Each object's world position (3), then the positions of its articulated joints (a button's press
        depth, a laptop's hinge angle). Names and order: :meth:`object_vector_names`.
        """
        sim, parts = self.scene.sim, []
        for name in sorted(self.scene.objects):
            obj = self.scene.objects[name]
            if SPECS[name].fixture:
                parts.append(sim.data.xpos[self.scene.body_ids[name]])
                parts.extend(np.atleast_1d(sim.data.get_joint_qpos(joint)) for joint in obj.joints)
            else:
                parts.append(np.asarray(sim.data.get_joint_qpos(obj.joints[0]))[:3])
        return np.concatenate(parts).astype(np.float64)

    def object_vector_names(self) -> list[str]:
        """The names of :meth:`object_vector`'s entries, e.g. ``pink_button.x``, ``laptop.<joint>``."""
        names: list[str] = []
        for name in sorted(self.scene.objects):
            names += [f"{name}.{axis}" for axis in "xyz"]
            if SPECS[name].fixture:
                names += [f"{name}.{joint}" for joint in self.scene.objects[name].joints]
        return names

    def _obs(self) -> dict[str, Any]:
        obs: dict[str, Any] = {"state": self._state(self._raw)}
        if self.cameras:
            obs["images"] = {c: self._render(c) for c in self.cameras}
        if self.segmentation_obs and self.cameras:
            obs["segmentation"] = {c: self.segmentation(c) for c in self.cameras}
        return obs

    def success(self) -> bool:
        """The task's success predicate on the current state."""
        return bool(self.spec_task.success(self.scene))

    # --- what data generation needs ---------------------------------------------------------------

    def object_state(self) -> dict[str, np.ndarray]:
        """Every object's pose (free-joint qpos, or a fixture's body pose; 7-D) and articulated joint qpos."""
        sim, state = self.scene.sim, {}
        for name, obj in self.scene.objects.items():
            if SPECS[name].fixture:
                bid = self.scene.body_ids[name]
                state[name] = np.concatenate([sim.model.body_pos[bid], sim.model.body_quat[bid]]).copy()
                for joint in obj.joints:
                    state[joint] = np.atleast_1d(sim.data.get_joint_qpos(joint)).copy()
            else:
                state[name] = np.asarray(sim.data.get_joint_qpos(obj.joints[0])).copy()
        return state

    def set_object_state(self, state: dict[str, np.ndarray]) -> None:
        """Put every object where ``state`` (from :meth:`object_state`, maybe of another robot's env) says."""
        sim = self.scene.sim
        for name, obj in self.scene.objects.items():
            if name not in state:
                raise KeyError(f"object state lacks {name!r} (task {self.spec_task.name})")
            value = np.asarray(state[name], np.float64)
            if SPECS[name].fixture:
                bid = self.scene.body_ids[name]
                sim.model.body_pos[bid], sim.model.body_quat[bid] = value[:3], value[3:7]
                for joint in obj.joints:
                    sim.data.set_joint_qpos(joint, float(np.asarray(state[joint]).reshape(-1)[0]))
                    sim.data.set_joint_qvel(joint, 0.0)
            else:
                sim.data.set_joint_qpos(obj.joints[0], value)
                sim.data.set_joint_qvel(obj.joints[0], np.zeros(6))
        sim.forward()
        self._raw = self.scene._get_observations(force_update=True)

    def perturb_positions(self, scale: float, rng: np.random.Generator) -> None:
        """Add uniform noise in [-scale, scale] to every position coordinate of the simulator.

        Robot joints, objects' free joints and articulations alike; the derived state is recomputed. What
        another CPU's floating point does to a contact-rich rollout: MuJoCo is bit-exact on one machine, but
        another instruction set rounds differently and contacts amplify the difference, so ~1e-6 shows on one
        machine the spread of outcomes a seed has across machines.
        """
        sim = self.scene.sim
        sim.data.qpos[:] = sim.data.qpos + rng.uniform(-scale, scale, sim.data.qpos.shape)
        sim.forward()
        self._raw = self.scene._get_observations(force_update=True)

    def eef_pos(self) -> np.ndarray:
        """World position (3,) of the end effector (the gripper's / right hand's grip site)."""
        return np.array(self.scene.sim.data.get_site_xpos(GRIP_SITE))

    def eef_pos_base(self) -> np.ndarray:
        """End-effector position (3,) in the robot base frame."""
        sim = self.scene.sim
        bid = sim.model.body_name2id(self.scene.robots[0].robot_model.root_body)
        rot = sim.data.body_xmat[bid].reshape(3, 3)
        return rot.T @ (self.eef_pos() - sim.data.body_xpos[bid])

    def calibration(self) -> dict[str, CameraCalibration]:
        """``{camera: CameraCalibration}`` for every camera of this env (OpenCV, upright stored images)."""
        return calibrations(
            self.scene.sim, {c: self.sim_cameras[c] for c in self.cameras}, self.height, self.width
        )

    def segmentation(self, camera: str) -> np.ndarray:
        """(H, W) int32 geom ids seen by ``camera`` (upright; -1 where no geom)."""
        if not self.scene.has_offscreen_renderer:
            raise RuntimeError("segmentation needs rendering: construct the env with at least one camera")
        self._activate_gl()
        seg = self.scene.sim.render(
            self.width, self.height, camera_name=self.sim_cameras[camera], segmentation=True
        )
        ids = np.where(seg[..., 0] == 5, seg[..., 1], -1)  # 5: mjOBJ_GEOM
        return np.ascontiguousarray(ids[::-1]).astype(np.int32)

    def geom_ids(self, prefix: str) -> set[int]:
        """Ids of every geom whose name starts with ``prefix`` (e.g. an object name, or GRIPPER_PREFIX)."""
        model = self.scene.sim.model
        return {i for i in range(model.ngeom) if (model.geom_id2name(i) or "").startswith(prefix)}

    # --- visual randomization ---------------------------------------------------------------------

    def _arena_materials(self) -> list[int]:
        model = self.scene.sim.model
        mats = set()
        for i in range(model.ngeom):
            name = model.geom_id2name(i) or ""
            if name.startswith(("floor", "wall", "table")) and model.geom_matid[i] >= 0:
                mats.add(int(model.geom_matid[i]))
        return sorted(mats)

    def _visual_state(self) -> dict[str, np.ndarray]:
        model = self.scene.sim.model
        return {
            "mat_rgba": model.mat_rgba.copy(),
            "light_diffuse": model.light_diffuse.copy(),
            "light_ambient": model.light_ambient.copy(),
            "light_dir": model.light_dir.copy(),
        }

    def _randomize_visuals(self, rng: np.random.Generator) -> None:
        model, base = self.scene.sim.model, self._visual_defaults
        model.mat_rgba[:] = base["mat_rgba"]
        for mat in self._arena_materials():
            model.mat_rgba[mat, :3] = rng.uniform(0.35, 1.0, 3)
        model.light_diffuse[:] = base["light_diffuse"] * rng.uniform(0.6, 1.2, (model.nlight, 1))
        model.light_ambient[:] = np.clip(
            base["light_ambient"] + rng.uniform(-0.05, 0.15, (model.nlight, 1)), 0, 1
        )
        direction = base["light_dir"] + rng.uniform(-0.3, 0.3, base["light_dir"].shape)
        model.light_dir[:] = direction / np.linalg.norm(direction, axis=1, keepdims=True).clip(1e-6)
        self.scene.sim.forward()  # light directions reach the renderer through mj_kinematics
        self._raw = self.scene._get_observations(force_update=True)
