"""``dcvla data merge``: GR00T v2 and v3.0 sources into one v3.0 dataset, read back value by value."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from framework.cli import main
from framework.core.errors import DatasetError, InvalidInputError
from framework.data.dataset import open_dataset
from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.merge import merge_datasets
from framework.data.samples import load_pairing
from framework.data.synthetic import write_synthetic_dataset
from framework.data.synthetic.config import SyntheticDataConfig
from tests.data.test_gr00t_v2 import CAMERAS, LENGTHS, MODALITY, _state, write_gr00t_dataset
from tests.helpers import write_experiment

OTHER_TASKS = ["open the microwave", "valid", "close the fridge"]
NUMERIC = ["observation.state", "action", "next.reward", "next.done"]
SLICES = [f"{group}.{name}" for group in ("state", "action") for name in MODALITY[group]]


def _no_leftovers(out: Path) -> None:
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("merge_sources")
    first = write_gr00t_dataset(base / "single_panda_gripper.OpenDrawer")
    second = write_gr00t_dataset(base / "single_panda_gripper.CloseDoor")
    (second / "meta/tasks.jsonl").write_text(
        "".join(json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(OTHER_TASKS))
    )
    return first, second


@pytest.fixture(scope="module")
def merged(sources: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("merged") / "panda"
    assert main(["data", "merge", *map(str, sources), "--out", str(out), "--vcodec", "h264"]) == 0
    return out


def test_merged_episodes_columns_and_frames(sources: tuple[Path, Path], merged: Path) -> None:
    ds = open_dataset(merged)
    assert isinstance(ds, LeRobotV3Dataset) and ds.fps == 20 and ds.robot_type == "PandaOmron"
    assert ds.num_episodes == 4 and [e.length for e in ds.episodes] == [*LENGTHS, *LENGTHS]
    assert ds.camera_keys == [f"observation.images.{c}" for c in CAMERAS]
    assert not [k for k in ds.features if k.startswith("annotation.")]
    assert ds.features["state.gripper_qpos"]["shape"] == [2]
    assert ds.tasks == ["open the drawer", "close the door", "open the microwave", "close the fridge"]
    record = json.loads((merged / "meta/merge.json").read_text())
    expected = [(s, e) for s in sources for e in range(len(LENGTHS))]
    assert [(Path(r["source"]), r["source_episode"]) for r in record["episodes"]] == [
        (s.resolve(), e) for s, e in expected
    ]
    assert [r["episode_index"] for r in record["episodes"]] == [0, 1, 2, 3]
    assert record["sources"] == [{"root": str(s.resolve()), "episodes": 2} for s in sources]
    for index, (root, episode) in enumerate(expected):
        src = open_dataset(root)
        n = src.episode(episode).length
        got = ds.read_columns(index, [*NUMERIC, *SLICES, "task_index"])
        want = src.read_columns(episode, [*NUMERIC, *SLICES, "task_index"])
        for key in [*NUMERIC, *SLICES]:
            np.testing.assert_array_equal(got[key], want[key].reshape(got[key].shape), err_msg=key)
        assert ds.tasks[int(got["task_index"][0])] == src.tasks[int(want["task_index"][0])]
        assert ds.episode(index).tasks == (src.tasks[int(want["task_index"][0])],)
        for camera in ds.camera_keys:
            a = ds.read_frames(camera, index, np.arange(n)).astype(np.float64)
            b = src.read_frames(camera, episode, np.arange(n)).astype(np.float64)
            assert a.shape == b.shape == (n, 32, 32, 3) and np.abs(a - b).mean() < 2.0
    all_state = np.concatenate([_state(e, n) for e, n in enumerate(LENGTHS)] * 2)  # both sources alike
    np.testing.assert_allclose(ds.stats["observation.state"]["mean"], all_state.mean(0), rtol=1e-6)
    np.testing.assert_allclose(ds.stats["state.gripper_qpos"]["max"], all_state.max(0)[14:16], rtol=1e-6)


def test_mismatch_is_an_error_naming_sources_and_feature(sources: tuple[Path, Path], tmp_path: Path) -> None:
    bad = shutil.copytree(sources[1], tmp_path / "single_panda_gripper.Bad")
    info = json.loads((bad / "meta/info.json").read_text())
    info["features"]["action"]["dtype"] = "float32"
    (bad / "meta/info.json").write_text(json.dumps(info))
    out = tmp_path / "out"
    with pytest.raises(
        DatasetError, match=r"single_panda_gripper.Bad.*'action'.*float32 \[12\].*float64.*OpenDrawer"
    ):
        merge_datasets([sources[0], bad], out, vcodec="h264")
    _no_leftovers(out)
    with pytest.raises(InvalidInputError, match="already exists"):
        merge_datasets([sources[0]], sources[1], vcodec="h264")


def _synthetic(root: Path, seed: int) -> tuple[Path, Path]:
    config = SyntheticDataConfig(
        num_tasks=1, episodes_per_task=2, min_length=8, max_length=10, image_size=32, seed=seed
    )
    write_synthetic_dataset(root / f"robot{seed}", config, demo_root=root / f"demo{seed}", vcodec="h264")
    return root / f"robot{seed}", root / f"demo{seed}"


def test_v3_sources_first_n_and_pairing(sources: tuple[Path, Path], tmp_path: Path) -> None:
    (r0, d0), (r1, d1) = _synthetic(tmp_path, 0), _synthetic(tmp_path, 1)
    with pytest.raises(DatasetError, match=r"robot0: feature '.*' is not in source .*OpenDrawer"):
        merge_datasets([sources[0], r0], tmp_path / "mixed", vcodec="h264")
    _no_leftovers(tmp_path / "mixed")

    robot = tmp_path / "merged_robot"
    merge_datasets([r0, r1], robot, episodes_per_source=1, vcodec="h264")
    ds = open_dataset(robot)
    assert ds.num_episodes == 2
    for index, root in enumerate((r0, r1)):
        src = open_dataset(root)
        np.testing.assert_array_equal(
            ds.read_columns(index, ["observation.state"])["observation.state"],
            src.read_columns(0, ["observation.state"])["observation.state"],
        )

    with pytest.raises(InvalidInputError, match=r"demo0.*pairing.json.*--pair-with"):
        merge_datasets([d0, d1], tmp_path / "nopair", vcodec="h264")
    _no_leftovers(tmp_path / "nopair")
    merge_datasets([r0], tmp_path / "robot_only0", episodes_per_source=1, vcodec="h264")
    with pytest.raises(DatasetError, match=r"paired_with 'robot1' is not a source"):  # fails mid-write
        merge_datasets([d0, d1], tmp_path / "wrong", vcodec="h264", pair_with=tmp_path / "robot_only0")
    _no_leftovers(tmp_path / "wrong")

    demo = tmp_path / "merged_demo"
    assert (
        main(
            [
                "data",
                "merge",
                str(d0),
                str(d1),
                "--out",
                str(demo),
                "--vcodec",
                "h264",
                "--pair-with",
                str(robot),
            ]
        )
        == 0
    )
    pairing = json.loads((demo / "meta/pairing.json").read_text())
    assert pairing["paired_with"] == "merged_robot"
    # each synthetic demo source pairs demo e with robot e; only robot episode 0 of each source was merged
    assert pairing["pairs"] == [[0, 0], [2, 1]]
    assert load_pairing(open_dataset(demo), ds) == {0: 0, 1: 2}


def test_train_two_steps_on_merged(merged: Path, tmp_path: Path) -> None:
    exp = write_experiment(
        tmp_path / "exp.yaml", (merged, merged), steps=2, batch_size=2, warmup_steps=0, checkpoint_every=2
    )
    config = yaml.safe_load(exp.read_text())
    config["data"].update(
        cameras=[f"observation.images.{c}" for c in CAMERAS],
        state_key="observation.state",
        action_key="action",
    )
    exp.write_text(yaml.safe_dump(config, sort_keys=False))
    run_dir = tmp_path / "run"
    assert main(["train", str(exp), "--out", str(run_dir), "--no-progress"]) == 0
    assert (run_dir / "checkpoints/step_00000002/model.safetensors").is_file()
    losses = [json.loads(line).get("loss") for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert len([x for x in losses if x is not None]) == 2
