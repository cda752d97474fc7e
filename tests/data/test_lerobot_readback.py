"""lerobot reads what dcvla writes: every dataset kind loads in lerobot 0.4.4's ``LeRobotDataset``.

Under the ``parity`` marker (it needs the parity venv of ``scripts/setup_parity_env.sh``; skipped unless
``DCVLA_PARITY_VENV`` points at it):

    DCVLA_PARITY_VENV=/path/to/venv .venv/bin/python -m pytest -m parity tests/data/test_lerobot_readback.py

For each kind (the tabletop benchmark's robot, demo and evaluation-demo sets; ``dcvla data synth`` with mp4
and with PNG cameras and its paired demos; ``dcvla data import-mcap``; ``dcvla data merge``) the script
``scripts/parity/lerobot_readback.py`` reads evenly spaced frames of every episode with lerobot in its own
process, and the frames, every numeric feature and the task string must equal what dcvla reads.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from framework.cli import main
from framework.data.dataset import open_dataset
from tests.helpers import REPO

pytestmark = pytest.mark.parity

SCRIPT = REPO / "scripts" / "parity" / "lerobot_readback.py"


@pytest.fixture(scope="module")
def parity_python() -> Path:
    venv = os.environ.get("DCVLA_PARITY_VENV")
    if not venv:
        pytest.skip("DCVLA_PARITY_VENV is not set (bash scripts/setup_parity_env.sh makes the venv)")
    python = Path(venv) / "bin" / "python"
    if not python.exists():
        pytest.fail(f"DCVLA_PARITY_VENV={venv}: no bin/python (run bash scripts/setup_parity_env.sh)")
    return python


def _lerobot_read(python: Path, root: Path, out: Path) -> tuple[dict, dict[str, np.ndarray]]:
    done = subprocess.run(
        [str(python), str(SCRIPT), str(root), str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONPATH": ""},
        timeout=600,
    )
    assert done.returncode == 0, f"lerobot could not read {root}:\n{done.stdout}\n{done.stderr[-4000:]}"
    with np.load(out / "frames.npz") as arrays:
        return json.loads((out / "picks.json").read_text()), dict(arrays)


def _assert_same_as_dcvla(python: Path, root: Path, out: Path) -> None:
    """lerobot's picks (metadata, cameras, numeric features, task strings) against dcvla's reader."""
    seen, arrays = _lerobot_read(python, root, out)
    ours = open_dataset(root)
    assert (seen["episodes"], seen["frames"], seen["fps"]) == (ours.num_episodes, ours.num_frames, ours.fps)
    assert seen["cameras"] == ours.camera_keys
    assert seen["picks"], f"{root}: lerobot gave no frames"
    for n, pick in enumerate(seen["picks"]):
        episode, frame = pick["episode"], pick["frame"]
        assert pick["task"] == ours.episode(episode).tasks[0], f"{root}: episode {episode}'s task"
        columns = ours.read_columns(episode, seen["numeric"])
        for key in seen["numeric"]:
            np.testing.assert_array_equal(
                arrays[f"{n}/{key}"],
                np.asarray(columns[key][frame], dtype=np.float64).reshape(-1),
                err_msg=f"{root}: {key} of episode {episode} frame {frame}",
            )
        for key in seen["cameras"]:
            np.testing.assert_array_equal(
                arrays[f"{n}/{key}"],
                ours.read_frames(key, episode, [frame])[0],
                err_msg=f"{root}: {key} of episode {episode} frame {frame}",
            )


def test_lerobot_reads_the_synthetic_datasets(parity_python: Path, tmp_path: Path) -> None:
    for videos in ("true", "false"):
        robot, demo = tmp_path / f"robot_{videos}", tmp_path / f"demo_{videos}"
        sets = ["num_tasks=2", "episodes_per_task=2", "min_length=10", "max_length=14", "image_size=32"]
        argv = ["data", "synth", str(robot), "--demo-out", str(demo), "--set", f"use_videos={videos}"]
        assert main([*argv, *[a for s in sets for a in ("--set", s)]]) == 0
        for root in (robot, demo):
            _assert_same_as_dcvla(parity_python, root, tmp_path / "read" / root.name)


def test_lerobot_reads_the_tabletop_benchmark(parity_python: Path, tmp_path: Path) -> None:
    pytest.importorskip("robosuite")
    out = tmp_path / "bench"
    argv = ["data", "generate", "tabletop", "--tasks", "press_button", "--episodes", "1", "--eval-seeds", "1"]
    assert main([*argv, "--image-size", "64", "--vcodec", "h264", "--no-progress", "--out", str(out)]) == 0
    roots = [
        out / "robot",
        out / "demos_gr1",
        out / "demos_panda",
        out / "eval/demos_gr1",
        out / "eval/demos_panda",
    ]
    for root in roots:
        _assert_same_as_dcvla(
            parity_python, root, tmp_path / "read" / root.relative_to(out).as_posix().replace("/", "_")
        )


def test_lerobot_reads_imported_mcap_and_merged_datasets(parity_python: Path, tmp_path: Path) -> None:
    from tests.data.mcap_helpers import write_json_mcap
    from tests.data.test_gr00t_v2 import write_gr00t_dataset
    from tests.data.test_mcap import json_map

    recordings = tmp_path / "rec"
    recordings.mkdir()
    write_json_mcap(recordings / "ep0.mcap")
    write_json_mcap(recordings / "ep1.mcap", offset=1)
    imported = tmp_path / "imported"
    assert (
        main(
            ["data", "import-mcap", str(recordings), "--map", str(json_map(tmp_path)), "--out", str(imported)]
        )
        == 0
    )
    _assert_same_as_dcvla(parity_python, imported, tmp_path / "read" / "imported")

    first = write_gr00t_dataset(tmp_path / "src" / "single_panda_gripper.OpenDrawer")
    second = write_gr00t_dataset(tmp_path / "src" / "single_panda_gripper.CloseDoor")
    merged = tmp_path / "merged"
    assert main(["data", "merge", str(first), str(second), "--out", str(merged), "--vcodec", "h264"]) == 0
    _assert_same_as_dcvla(parity_python, merged, tmp_path / "read" / "merged")
