"""The tabletop scene: a robosuite ``ManipulationEnv`` with the raised short table, our cameras and objects.

The table follows the GR1 recipe of ``shared/reference/stack.md`` (``table_full_size=(0.4, 0.6, 0.05)``,
``table_offset=(-0.05, -0.15, 0.97)``): the GR1's base then stands at (-0.35, 0, 0.95) and its right hand
reaches the table's right half. A single arm (the Panda, or a substitute demonstrator) stands where it stands
at robosuite's 0.8 m table, 0.2 m further back ((-0.56, 0, 1.062) for the Panda, raised 0.15 m with the
table): at the short table's base position (-0.36, 0, 0.912) the Panda could not reach the GR1's work area
(objects 0.16 m in front of its base) and its reset gripper hovered only 4 cm above the table.
Layouts come from :func:`layout.sample_layout` with a generator the caller seeds (``scene.layout_rng``), so
one seed gives one layout whichever robot stands at the table.
"""

from __future__ import annotations

from framework.benchmarks.tabletop import import_robosuite

import_robosuite()  # before robosuite's own imports below: the GL backend, quiet logs, a clear error

from collections.abc import Mapping, Sequence

import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.tasks import ManipulationTask

from framework.benchmarks.tabletop.layout import (
    TABLE_FULL_SIZE,
    TABLE_OFFSET,
    TABLE_TOP,
    Placement,
    sample_layout,
    yaw_quat,
)
from framework.benchmarks.tabletop.objects import LAPTOP_OPEN, SPECS, make_object
from framework.benchmarks.tabletop.render_meshes import simplify_meshes_in_xml

ARM_BASE_RAISE = 0.15  # a single arm's base is raised by this (its reset gripper hovers 19 cm up the table)

# name -> (position, look-at point, vertical field of view in degrees); both frame the GR1's and the
# Panda's work area including objects lifted 15 cm.
CAMERAS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float], float]] = {
    "front": ((0.5, -0.14, 1.62), (-0.1, -0.15, 0.99), 45.0),
    "side": ((-0.08, -0.92, 1.34), (-0.06, -0.12, 1.02), 45.0),
}


def look_at_quat(pos: Sequence[float], target: Sequence[float]) -> np.ndarray:
    """MuJoCo camera quaternion (w, x, y, z) at ``pos`` looking at ``target`` with world +z up in the image.

    A MuJoCo camera looks along its -z axis with +y up in the image.
    """
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rot = np.stack([right, up, -forward], axis=1)  # columns: camera x, y, z in world
    w = np.sqrt(max(1e-12, 1.0 + np.trace(rot))) / 2.0
    quat = np.array(
        [
            w,
            (rot[2, 1] - rot[1, 2]) / (4 * w),
            (rot[0, 2] - rot[2, 0]) / (4 * w),
            (rot[1, 0] - rot[0, 1]) / (4 * w),
        ]
    )
    return quat / np.linalg.norm(quat)


# No multisampling and no mirror reflections in offscreen images: on a CPU (Mesa llvmpipe) this roughly
# halves the cost of a camera image (side by side: `python -m framework.benchmarks.tabletop.bench_render`),
# which dominates data generation and evaluation. Physics is untouched.
FAST_RENDERING = True
# Visual-only robot meshes decimated to at most a tenth of their faces (render_meshes.py): llvmpipe's cost
# follows the triangles drawn; physics (collision meshes, inertias) is untouched.
SIMPLE_RENDER_MESHES = True


class TabletopScene(ManipulationEnv):
    """The raised short table with our objects and cameras, for one robot (Panda or GR1).

    Args:
        robots: robosuite robot name ("Panda", "GR1ArmsOnly", ...).
        placements: Where each object goes at reset (also which objects the scene holds).
        **kwargs: Passed to ``ManipulationEnv`` (controller_configs, cameras, renderer flags, ...).
    """

    def __init__(self, robots: str, placements: Sequence[Placement], **kwargs) -> None:
        self.placements = tuple(placements)
        self.table_full_size = TABLE_FULL_SIZE
        self.table_offset = np.array(TABLE_OFFSET)
        self.layout_rng = np.random.default_rng(0)  # seeded by the caller before each reset
        self.layout: dict[str, tuple[float, float, float]] = {}
        self.objects: dict = {}
        super().__init__(robots=robots, **kwargs)

    def _initialize_sim(self, xml_string: str | None = None) -> None:
        """Build the simulation, then turn off offscreen multisampling (see ``FAST_RENDERING``).

        A scene that renders gets decimated visual meshes (see ``SIMPLE_RENDER_MESHES``).
        """
        if SIMPLE_RENDER_MESHES and self.has_offscreen_renderer:
            xml_string = simplify_meshes_in_xml(xml_string or self.model.get_xml())
        super()._initialize_sim(xml_string)
        if FAST_RENDERING:
            self.sim.model.vis.quality.offsamples = 0  # read when the render context is created

    def _reset_internal(self) -> None:
        super()._reset_internal()  # creates the offscreen render context on the first reset
        context = self.sim._render_context_offscreen
        if FAST_RENDERING and context is not None:
            import mujoco

            context.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0

    def reward(self, action: np.ndarray | None = None) -> float:
        """Unused: the gymnasium wrapper scores tasks (see tasks.py)."""
        return 0.0

    def _load_model(self) -> None:
        super()._load_model()
        robot = self.robots[0]
        offset = robot.robot_model.base_xpos_offset["table"]
        if self.robots[0].is_mobile or len(self.robots[0].arms) > 1:  # the GR1: its measured recipe
            robot.robot_model.set_base_xpos(offset(self.table_full_size[0]))
        else:  # a single arm: where it stands at a 0.8 m table, raised to the table's height
            robot.robot_model.set_base_xpos(np.array(offset(0.8)) + np.array([0.0, 0.0, ARM_BASE_RAISE]))
        arena = TableArena(
            table_full_size=self.table_full_size,
            table_friction=(1.0, 5e-3, 1e-4),
            table_offset=self.table_offset,
        )
        arena.set_origin([0, 0, 0])
        for name, (pos, target, fovy) in CAMERAS.items():
            arena.set_camera(name, pos, look_at_quat(pos, target), camera_attribs={"fovy": f"{fovy:g}"})
        self.objects = {p.name: make_object(p.name) for p in self.placements}
        self.model = ManipulationTask(
            mujoco_arena=arena,
            mujoco_robots=[robot.robot_model],
            mujoco_objects=list(self.objects.values()),
        )

    def _setup_references(self) -> None:
        super()._setup_references()
        self.body_ids = {
            name: self.sim.model.body_name2id(obj.root_body) for name, obj in self.objects.items()
        }

    def object_pose(self, name: str) -> np.ndarray:
        """World pose (x, y, z, qw, qx, qy, qz) of an object's root body."""
        bid = self.body_ids[name]
        return np.concatenate([self.sim.data.body_xpos[bid], self.sim.data.body_xquat[bid]])

    def place(self, layout: Mapping[str, tuple[float, float, float]]) -> None:
        """Put every object at its (x, y, yaw) on the table top (fixtures via body_pos, others via qpos)."""
        for name, (x, y, yaw) in layout.items():
            obj = self.objects[name]
            pos = np.array([x, y, TABLE_TOP - obj.bottom_offset[2] + (0.0 if SPECS[name].fixture else 0.001)])
            quat = yaw_quat(yaw)
            if SPECS[name].fixture:
                bid = self.body_ids[name]
                self.sim.model.body_pos[bid] = pos
                self.sim.model.body_quat[bid] = quat
            else:
                self.sim.data.set_joint_qpos(obj.joints[0], np.concatenate([pos, quat]))
                self.sim.data.set_joint_qvel(obj.joints[0], np.zeros(6))
        if "laptop" in self.objects:
            self.sim.data.set_joint_qpos("laptop_hinge", LAPTOP_OPEN)
        self.layout = dict(layout)

    def _reset_internal(self) -> None:
        super()._reset_internal()
        self.place(sample_layout(self.placements, self.layout_rng))
