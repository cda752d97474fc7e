"""TabletopEnv: gymnasium contract, seeded layouts, paired object states, upright images, calibration."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("robosuite")

from gymnasium.utils.env_checker import check_env

from framework.benchmarks.tabletop.env import GRIPPER_PREFIX, TabletopEnv
from framework.benchmarks.tabletop.tasks import TASKS

SIZE = 32

EXPECTED = {
    "pick_coke": ("Grab the coke can and lift it up", "pick_place"),
    "stack_blocks": ("Stack the blue block on top of the green block", "stack"),
    "stack_cups": ("Stack the orange cup onto the green cup", "stack"),
    "close_laptop": ("Close the laptop lid fully", "articulated"),
    "pick_block": ("Grab the green block and lift it up", "pick_place"),
    "pick_cup": ("Grab the blue cup and lift it up", "pick_place"),
    "press_button": ("Press the pink button", "articulated"),
    "stack_blocks_swapped": ("Stack the green block on top of the blue block", "stack"),
    "press_blue_button": ("Press the blue button", "articulated"),
    "push_block": ("Push the red block onto the yellow square", "push"),
    "push_can": ("Push the coke can onto the yellow square", "push"),
    "place_block_on_plate": ("Put the red block on the plate", "pick_place"),
    "which_button_pink": ("Press the button the demonstration presses", "articulated"),
    "which_button_blue": ("Press the button the demonstration presses", "articulated"),
    "which_push_block": ("Push the object the demonstration pushes onto the yellow square", "push"),
    "which_push_can": ("Push the object the demonstration pushes onto the yellow square", "push"),
    "which_block_blue": ("Lift the block the demonstration lifts", "pick_place"),
    "which_block_green": ("Lift the block the demonstration lifts", "pick_place"),
}


def test_registry_has_the_twelve_tasks_and_the_demo_needed_families():
    assert {name: (t.instruction, t.category) for name, t in TASKS.items()} == EXPECTED
    for task in TASKS.values():
        assert task.demo_camera in ("front", "side")
        assert set(task.target) <= set(task.objects)
        assert len(task.objects) > len(task.target), f"{task.name} has no distractor"


@pytest.mark.parametrize("family", ["which_button", "which_push", "which_block"])
def test_a_family_s_tasks_differ_in_the_target_only(family):
    """Same instruction, same objects, same layout at every seed: nothing but the demo tells the target."""
    from framework.benchmarks.tabletop.tasks import FAMILIES

    first, second = (TASKS[t] for t in FAMILIES[family])
    assert first.instruction == second.instruction and first.placements == second.placements
    assert first.target != second.target and first.split == second.split == "demo_needed"
    envs = [TabletopEnv(t, cameras=()) for t in FAMILIES[family]]
    for seed in (0, 7):
        for env in envs:
            env.reset(seed=seed)
        poses = [{o: env.scene.object_pose(o) for o in first.objects} for env in envs]
        for name in first.objects:
            np.testing.assert_allclose(poses[0][name], poses[1][name], err_msg=f"{family} seed {seed} {name}")
    for env in envs:
        env.close()


@pytest.fixture(scope="module")
def camera_env():
    env = TabletopEnv("stack_blocks", cameras=("front", "side", "wrist"), image_size=SIZE)
    yield env
    env.close()


@pytest.mark.parametrize("task", sorted(TASKS))
def test_check_env_panda(task):
    env = TabletopEnv(task, cameras=())
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs["state"].shape == (9,) and env.action_space.shape == (7,)
    env.close()


def test_check_env_with_images(camera_env):
    check_env(camera_env, skip_render_check=True)
    obs, _ = camera_env.reset(seed=0)
    assert set(obs["images"]) == {"front", "side", "wrist"}
    assert all(img.shape == (SIZE, SIZE, 3) and img.dtype == np.uint8 for img in obs["images"].values())


def test_check_env_gr1():
    env = TabletopEnv("press_button", robot="gr1", cameras=())
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs["state"].shape == (18,) and env.action_space.shape == (24,)
    env.close()


def test_reset_is_deterministic_per_seed():
    env = TabletopEnv("push_block", cameras=())
    first = env.reset(seed=7) and env.object_state()
    env.reset(seed=8)
    other = env.object_state()
    env.reset(seed=7)
    again = env.object_state()
    assert all(np.array_equal(first[k], again[k]) for k in first)
    assert not all(np.allclose(first[k], other[k]) for k in first)
    env.close()


@pytest.mark.parametrize("task", ["stack_cups", "close_laptop", "press_button"])
def test_gr1_starts_from_panda_object_state(task):
    panda = TabletopEnv(task, cameras=())
    gr1 = TabletopEnv(task, robot="gr1", cameras=())
    panda.reset(seed=3)
    state = panda.object_state()
    gr1.reset(seed=11, options={"object_state": state})
    copied = gr1.object_state()
    assert set(copied) == set(state)
    for key in state:
        np.testing.assert_allclose(copied[key], state[key], atol=1e-6)
    for name in panda.scene.objects:
        np.testing.assert_allclose(gr1.scene.object_pose(name), panda.scene.object_pose(name), atol=1e-6)
    panda.close()
    gr1.close()


def test_images_are_upright_and_objects_project_onto_their_masks(camera_env):
    camera_env.reset(seed=2)
    calibration = camera_env.calibration()
    assert not calibration["wrist"].static
    table = camera_env.geom_ids("table_visual")
    for camera in ("front", "side"):
        seg = camera_env.segmentation(camera)
        rows, _ = np.nonzero(np.isin(seg, list(table)))
        assert rows.mean() > SIZE / 2, f"{camera}: the table should fill the lower half"
        for name in ("blue_block", "green_block"):
            rows, cols = np.nonzero(np.isin(seg, list(camera_env.geom_ids(name))))
            uv, valid, _ = calibration[camera].project(camera_env.scene.object_pose(name)[:3])
            assert valid
            pixel = uv * SIZE - 0.5
            assert abs(pixel[0] - cols.mean()) < 1.5 and abs(pixel[1] - rows.mean()) < 1.5, (camera, name)


@pytest.mark.parametrize("robot", ["panda", "gr1"])
def test_projected_eef_lands_on_the_gripper(robot):
    """Over an expert episode, the projected grip site lies inside the gripper's silhouette.

    The silhouette is the convex hull of the gripper's segmentation pixels: the grip site sits between the
    fingers, where the mask itself has a gap. For the GR1 (demos only, no trace labels) the grip site lies
    at the edge of the hand (inside its silhouette in 15 of 30 checks, always within 3 px of its pixels).
    """
    from scipy.spatial import Delaunay

    from framework.benchmarks.tabletop.experts import make_expert

    env = TabletopEnv("pick_block", robot=robot, cameras=("front", "side"), image_size=64)
    obs, _ = env.reset(seed=1)
    calibration = env.calibration()
    gripper = list(env.geom_ids(GRIPPER_PREFIX))
    expert = make_expert(env)
    checked, inside = 0, 0
    for step in range(120):
        if step % 8 == 0:
            for camera in ("front", "side"):
                mask = np.isin(env.segmentation(camera), gripper)
                uv, valid, _ = calibration[camera].project(env.eef_pos())
                if not valid or mask.sum() < 12:
                    continue
                col, row = uv * 64 - 0.5
                rows, cols = np.nonzero(mask)
                pixels = np.stack([rows, cols], 1).astype(float)
                checked += 1
                inside += bool(Delaunay(pixels).find_simplex([row, col]) >= 0)
                assert np.min(np.hypot(rows - row, cols - col)) <= 3.0, (robot, camera, step)
        obs, _, terminated, _, _ = env.step(expert.act(obs))
        if terminated:
            break
    assert checked >= 6
    if robot == "panda":  # the policy embodiment, whose trace labels are these projections
        assert inside >= 0.9 * checked, (robot, inside, checked)
    env.close()


def test_visual_randomization_changes_pixels_not_physics():
    plain = TabletopEnv("pick_cup", cameras=("front",), image_size=SIZE)
    varied = TabletopEnv("pick_cup", cameras=("front",), image_size=SIZE, visual_randomization=True)
    a, _ = plain.reset(seed=5)
    b, _ = varied.reset(seed=5)
    c, _ = varied.reset(seed=5)
    assert np.array_equal(b["images"]["front"], c["images"]["front"])
    assert np.abs(a["images"]["front"].astype(int) - b["images"]["front"].astype(int)).mean() > 2
    sa, sb = plain.object_state(), varied.object_state()
    assert all(np.array_equal(sa[k], sb[k]) for k in sa)
    plain.close()
    varied.close()


def test_privileged_state_appends_every_objects_position_and_joints():
    """The debugging switch: state = the robot state, then per object (name order) its position and its
    articulated joints, read here from object_state() (qpos / fixture body pose), not object_vector()."""
    plain = TabletopEnv("press_button", cameras=())
    privileged = TabletopEnv("press_button", cameras=(), privileged_state=True)
    check_env(privileged, skip_render_check=True)
    robot, _ = plain.reset(seed=5)
    obs, _ = privileged.reset(seed=5)
    objects = privileged.object_state()
    expected = []
    for name in ("blue_button", "green_block", "orange_cup", "pink_button"):  # sorted by hand
        expected += list(objects[name][:3])
        expected += [float(objects[f"{name}_press"][0])] if name.endswith("_button") else []
    np.testing.assert_array_equal(obs["state"][:9], robot["state"])
    np.testing.assert_allclose(obs["state"][9:], expected, atol=1e-6)
    assert privileged.observation_space["state"].shape == (9 + len(expected),)
    assert len(privileged.object_vector_names()) == len(expected)
    assert privileged.object_vector_names()[-1] == "pink_button.pink_button_press"
    for _ in range(3):  # the physics is unchanged: both envs move alike
        robot, *_ = plain.step(np.full(7, 0.5, np.float32))
        obs, *_ = privileged.step(np.full(7, 0.5, np.float32))
    np.testing.assert_array_equal(obs["state"][:9], robot["state"])
    plain.close()
    privileged.close()
