"""GR00T RoboCasa trace labels: merge -> ``dcvla data add-traces --robocasa`` -> SeeTraceAct's samples.

The sources are small GR00T v2 datasets shaped like ``single_panda_gripper.<Task>`` (PandaOmron state 16
with the base-relative end-effector position at 7:10, left / right / wrist views). Expected labels are
computed here with scipy's quaternion and the pinhole formula written out, from RoboCasa's mount facts.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_gr00t_v2 import LENGTHS, SIZE, write_gr00t_dataset

from framework.cli import main
from framework.core.errors import DatasetError
from framework.data.add_traces import add_traces
from framework.data.lerobot_v3 import LeRobotV3Dataset

CAMERAS = ("left_view", "right_view", "wrist_view")
EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments" / "robocasa_dc"
# RoboCasa v0.2 CAM_CONFIGS["DEFAULT"] (robocasa/utils/camera_utils.py): pos, quat (w, x, y, z), fovy 60
MOUNTS = {
    "left_view": ((-0.5, 0.35, 1.05), (0.55623853, 0.29935253, -0.37678665, -0.6775092)),
    "right_view": (
        (-0.5, -0.35, 1.05),
        (0.6775091886520386, 0.3767866790294647, -0.2993525564670563, -0.55623859167099),
    ),
}


def _eef(episode: int, length: int) -> np.ndarray:
    """Base-relative end-effector positions in front of the base (metres), (length, 3)."""
    t = np.arange(length)[:, None] / max(length - 1, 1)
    return np.array([0.45, -0.1 + 0.2 * episode, -0.05]) + t * np.array([0.2, 0.05, 0.2])


def _state(episode: int, length: int) -> np.ndarray:
    state = np.zeros((length, 16), np.float32)
    state[:, 7:10] = _eef(episode, length)
    state[:, 3] = 1.0  # identity base rotation (w, x, y, z)
    return state


def _expected_uv(points: np.ndarray, camera: str) -> np.ndarray:
    """(T, 2) normalized (u, v) in the upright image, written out independently of the code under test."""
    pos, (w, x, y, z) = MOUNTS[camera]
    axes = Rotation.from_quat([x, y, z, w]).as_matrix()  # MuJoCo camera axes in the base frame
    local = (points - np.array(pos)) @ axes  # MuJoCo camera coordinates: x right, y up, looking down -z
    f = 0.5 * SIZE / np.tan(np.deg2rad(30.0))
    col = f * local[:, 0] / -local[:, 2] + (SIZE - 1) / 2
    row = -f * local[:, 1] / -local[:, 2] + (SIZE - 1) / 2  # rows grow downwards in the upright image
    return np.stack([(col + 0.5) / SIZE, (row + 0.5) / SIZE], axis=1)


@pytest.fixture(scope="module")
def robocasa_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``<root>/category_balanced_same/panda``: two tasks merged, with the RoboCasa trace labels."""
    base = tmp_path_factory.mktemp("robocasa")
    sources = [
        write_gr00t_dataset(base / f"src/single_panda_gripper.{task}", cameras=CAMERAS, state=_state)
        for task in ("CloseDrawer", "OpenDrawer")
    ]
    panda = base / "root/category_balanced_same/panda"
    assert main(["data", "merge", *map(str, sources), "--out", str(panda), "--vcodec", "h264"]) == 0
    assert main(["data", "add-traces", str(panda), "--robocasa"]) == 0
    return base / "root"


def test_labels_are_the_projected_base_relative_positions(robocasa_root: Path) -> None:
    ds = LeRobotV3Dataset(robocasa_root / "category_balanced_same/panda")
    for key in ("observation.trace.left_view", "observation.trace_valid.right_view", "observation.eef_pos"):
        assert key in ds.features and key in ds.stats
    assert "observation.trace.wrist_view" not in ds.features  # the wrist camera rides on the hand
    cameras = json.loads((ds.root / "meta/cameras.json").read_text())
    assert sorted(cameras) == ["observation.images.left_view", "observation.images.right_view"]
    for episode in range(ds.num_episodes):
        length = ds.episode(episode).length
        source_episode = episode % len(LENGTHS)  # two sources of LENGTHS episodes each, in order
        points = _eef(source_episode, length).astype(np.float32).astype(np.float64)
        columns = ds.read_columns(
            episode, ["observation.eef_pos", *(f"observation.trace.{c}" for c in MOUNTS)]
        )
        np.testing.assert_allclose(columns["observation.eef_pos"], points, atol=1e-6)
        for camera in MOUNTS:
            uv = columns[f"observation.trace.{camera}"]
            np.testing.assert_allclose(uv, _expected_uv(points, camera), atol=1e-5)
            valid = ds.read_columns(episode, [f"observation.trace_valid.{camera}"])
            assert valid[f"observation.trace_valid.{camera}"].tolist() == [1.0] * length


def test_a_gr00t_v2_download_is_pointed_at_merge(tmp_path: Path) -> None:
    root = write_gr00t_dataset(tmp_path / "single_panda_gripper.CloseDrawer", cameras=CAMERAS, state=_state)
    with pytest.raises(DatasetError, match=r"info\.json.*GR00T LeRobot v2.*dcvla data merge"):
        add_traces(root, preset="robocasa")


def test_seetraceact_runs_prepare_their_data(robocasa_root: Path) -> None:
    """Table 1's and Table 2's SeeTraceAct runs (2-D and 3-D traces) of the category-balanced split build
    their training samples, trace targets included, on the labelled same-emb data (Table 2's cross-emb
    setting is overridden to same: the test writes no paired GR-1 demos)."""
    from framework.config.loader import load_experiment
    from framework.training.data import build_training_data
    from methods.seetraceact.method import SeeTraceActMethod

    overrides = [f"data.benchmark.root={robocasa_root}", "data.num_workers=0"]
    runs = [
        run
        for name in ("table1.yaml", "table2_ablations.yaml")
        for run in load_experiment(
            EXPERIMENTS / name, [*overrides, *(["data.benchmark.demos=same"] if "table2" in name else [])]
        )
        if run.config.method.type == "seetraceact"
        and run.config.data.benchmark.split == "category_balanced"
        and run.config.data.benchmark.demos == "same"
    ]
    assert {r.config.method.trace for r in runs} >= {"2d", "3d"}
    for run in runs:
        data = build_training_data(run.config)
        # the method's own data_requirements, on its config (building the method would load V-JEPA 2)
        requirements = SeeTraceActMethod.data_requirements(SimpleNamespace(config=run.config.method))
        samples = data.samples_for(requirements)
        sample = samples[0]
        if run.config.method.trace == "2d":
            assert (
                sample["trace_left_view"].shape == (5, 2) and sample["trace_valid_right_view"].shape[0] == 5
            )
        elif run.config.method.trace == "3d":
            assert sample["trace_eef"].shape == (5, 3)
