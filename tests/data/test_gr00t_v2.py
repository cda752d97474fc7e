"""GR00T LeRobot v2 + meta/modality.json datasets: read back value by value, and train on one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from framework.core.errors import DatasetError
from framework.data.dataset import open_dataset
from framework.data.gr00t_v2 import Gr00tV2Dataset
from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.video import encode_video

FPS = 20
LENGTHS = (10, 12)
SIZE = 32
CAMERAS = ("left_view", "wrist_view")
TASKS = ["open the drawer", "valid", "close the door"]
ANNOTATION = (0, 2)  # task_description index per episode
# RoboCasa PandaOmron's modality layout (robocasa groot_dataset_assets/PandaOmron_modality.json).
MODALITY = {
    "state": {
        "base_position": {"start": 0, "end": 3},
        "base_rotation": {"start": 3, "end": 7},
        "end_effector_position_relative": {"start": 7, "end": 10},
        "end_effector_rotation_relative": {"start": 10, "end": 14},
        "gripper_qpos": {"start": 14, "end": 16},
    },
    "action": {
        "base_motion": {"start": 0, "end": 4},
        "control_mode": {"start": 4, "end": 5},
        "end_effector_position": {"start": 5, "end": 8},
        "end_effector_rotation": {"start": 8, "end": 11},
        "gripper_close": {"start": 11, "end": 12},
    },
    "video": {name: {"original_key": f"observation.images.{name}"} for name in CAMERAS},
    "annotation": {"human.action.task_description": {}, "human.validity": {}},
}


def _state(episode: int, length: int) -> np.ndarray:
    t = np.arange(length, dtype=np.float32)[:, None]
    return (episode * 100 + t + np.arange(16, dtype=np.float32)[None] / 100).astype(np.float32)


def _action(episode: int, length: int) -> np.ndarray:
    t = np.arange(length, dtype=np.float32)[:, None]
    return (-(episode * 100) - t - np.arange(12, dtype=np.float32)[None] / 100).astype(np.float32)


def _frames(episode: int, camera: int, length: int) -> np.ndarray:
    values = 20 + 10 * np.arange(length) + 40 * camera + 5 * episode
    return np.broadcast_to(values[:, None, None, None], (length, SIZE, SIZE, 3)).astype(np.uint8).copy()


def write_gr00t_dataset(
    root: Path,
    with_stats: bool = True,
    cameras: tuple[str, ...] = CAMERAS,
    lead_frames: int = 0,
    egoview: bool = False,
    state=None,
) -> Path:
    """A 2-episode GR00T-style v2.1 dataset (PandaOmron state 16 / action 12, 32x32 h264 cameras).

    Args:
        root: Where to write it.
        with_stats: Write ``meta/stats.json``.
        cameras: Camera names (``observation.images.<name>``, listed in modality.json).
        lead_frames: Video frames before the first row: the rows' timestamps start at ``lead_frames / fps``
            (``robot_sim.PickNPlace``: 1, timestamps from 0.05 s) and each video has that many more frames.
        egoview: Also declare ``observation.images.egoview`` (dtype video) in info.json only, with no
            files and no modality.json entry (as ``robot_sim.PickNPlace`` does).
        state: ``state(episode, length) -> (length, 16)`` (default: :func:`_state`).
    """
    state_of = state or _state
    features = {
        **{
            f"observation.images.{c}": {
                "dtype": "video",
                "shape": [SIZE, SIZE, 3],
                "names": ["height", "width", "channel"],
                "video_info": {"video.fps": float(FPS), "video.codec": "h264"},
            }
            for c in (*cameras, *(("egoview",) if egoview else ()))
        },
        "observation.state": {"dtype": "float64", "shape": [16], "names": None},
        "action": {"dtype": "float64", "shape": [12], "names": None},
        "timestamp": {"dtype": "float64", "shape": [1], "names": None},
        "annotation.human.action.task_description": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
        "annotation.human.validity": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "next.reward": {"dtype": "float64", "shape": [1], "names": None},
        "next.done": {"dtype": "bool", "shape": [1], "names": None},
    }
    info = {
        "codebase_version": "v2.1",
        "robot_type": "PandaOmron",
        "total_episodes": len(LENGTHS),
        "total_frames": sum(LENGTHS),
        "total_tasks": len(TASKS),
        "total_videos": len(LENGTHS) * len(cameras),
        "total_chunks": 1,
        "chunks_size": 1000,
        "fps": FPS,
        "splits": {"train": f"0:{len(LENGTHS)}"},
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
        "features": features,
    }
    meta = root / "meta"
    meta.mkdir(parents=True)
    (meta / "info.json").write_text(json.dumps(info, indent=4))
    modality = {**MODALITY, "video": {c: {"original_key": f"observation.images.{c}"} for c in cameras}}
    (meta / "modality.json").write_text(json.dumps(modality, indent=4))
    (meta / "tasks.jsonl").write_text(
        "".join(json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(TASKS))
    )
    episodes = [
        {"episode_index": e, "tasks": [TASKS[ANNOTATION[e]], "valid"], "length": n}
        for e, n in enumerate(LENGTHS)
    ]
    (meta / "episodes.jsonl").write_text("".join(json.dumps(row) + "\n" for row in episodes))
    start = 0
    states, actions = [], []
    for e, n in enumerate(LENGTHS):
        state, action = state_of(e, n).astype(np.float64), _action(e, n).astype(np.float64)
        states.append(state), actions.append(action)
        table = pa.table(
            {
                "observation.state": pa.array(state.tolist(), pa.list_(pa.float64())),
                "action": pa.array(action.tolist(), pa.list_(pa.float64())),
                "timestamp": pa.array((lead_frames + np.arange(n)) / FPS),
                "annotation.human.action.task_description": pa.array([ANNOTATION[e]] * n, pa.int64()),
                "task_index": pa.array([1] * n, pa.int64()),  # GR00T's task_index is not the instruction
                "annotation.human.validity": pa.array([1] * n, pa.int64()),
                "episode_index": pa.array([e] * n, pa.int64()),
                "index": pa.array(np.arange(start, start + n), pa.int64()),
                "next.reward": pa.array([0.0] * (n - 1) + [1.0]),
                "next.done": pa.array([False] * (n - 1) + [True]),
            }
        )
        path = root / f"data/chunk-000/episode_{e:06d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, path)
        for c, camera in enumerate(cameras):
            video = root / f"videos/chunk-000/observation.images.{camera}/episode_{e:06d}.mp4"
            video.parent.mkdir(parents=True, exist_ok=True)
            encode_video(video, _frames(e, c, n + lead_frames), FPS, codec="h264")
        start += n
    if with_stats:
        stats = {}
        for key, values in (
            ("observation.state", np.concatenate(states)),
            ("action", np.concatenate(actions)),
        ):
            stats[key] = {
                "mean": values.mean(0).tolist(),
                "std": values.std(0).tolist(),
                "min": values.min(0).tolist(),
                "max": values.max(0).tolist(),
                "q01": np.quantile(values, 0.01, axis=0).tolist(),
                "q99": np.quantile(values, 0.99, axis=0).tolist(),
            }
        (meta / "stats.json").write_text(json.dumps(stats))
    return root


@pytest.fixture(scope="module")
def gr00t_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_gr00t_dataset(tmp_path_factory.mktemp("gr00t") / "single_panda_gripper.OpenDrawer")


def test_open_dataset_picks_the_reader_by_version(gr00t_root: Path, tiny_datasets) -> None:
    assert isinstance(open_dataset(gr00t_root), Gr00tV2Dataset)
    assert isinstance(open_dataset(tiny_datasets[0]), LeRobotV3Dataset)


def test_metadata_episodes_and_tasks(gr00t_root: Path) -> None:
    ds = open_dataset(gr00t_root)
    assert ds.codebase_version == "v2.1" and ds.fps == FPS and ds.robot_type == "PandaOmron"
    assert ds.num_episodes == 2 and ds.num_frames == sum(LENGTHS) and ds.tasks == TASKS
    assert ds.camera_keys == [f"observation.images.{c}" for c in CAMERAS] == ds.video_keys
    assert [e.length for e in ds.episodes] == list(LENGTHS)
    assert ds.episode(1).tasks == ("close the door", "valid")
    assert (ds.episode(1).dataset_from_index, ds.episode(1).dataset_to_index) == (10, 22)
    assert ds.features["state.end_effector_position_relative"]["shape"] == [3]
    assert ds.features["action.gripper_close"]["shape"] == [1]
    assert ds.modality.videos["video.wrist_view"] == "observation.images.wrist_view"


def test_columns_and_slices_value_by_value(gr00t_root: Path) -> None:
    ds = open_dataset(gr00t_root)
    for e, n in enumerate(LENGTHS):
        keys = ["observation.state", "action", "task_index", "annotation.human.validity", *ds.modality.slices]
        cols = ds.read_columns(e, keys)
        np.testing.assert_allclose(cols["observation.state"], _state(e, n), rtol=0, atol=1e-6)
        np.testing.assert_allclose(cols["action"], _action(e, n), rtol=0, atol=1e-6)
        assert cols["task_index"].shape == (n,) and set(cols["task_index"]) == {ANNOTATION[e]}
        assert ds.tasks[int(cols["task_index"][0])] == TASKS[ANNOTATION[e]]
        assert set(cols["annotation.human.validity"]) == {1}
        for group, spec in (("state", MODALITY["state"]), ("action", MODALITY["action"])):
            full = cols["observation.state" if group == "state" else "action"]
            for name, bounds in spec.items():
                np.testing.assert_array_equal(
                    cols[f"{group}.{name}"], full[:, bounds["start"] : bounds["end"]]
                )
    gripper = ds.read_columns(1, ["state.gripper_qpos"])["state.gripper_qpos"]
    np.testing.assert_allclose(gripper[3], [103.14, 103.15], atol=1e-6)
    with pytest.raises(KeyError, match=r"state\.gripper_qpos"):
        ds.read_columns(0, ["state.gripper_qpo"])


def test_frames_by_key_and_alias(gr00t_root: Path) -> None:
    ds = open_dataset(gr00t_root)
    for e, n in enumerate(LENGTHS):
        for c, camera in enumerate(CAMERAS):
            frames = ds.read_frames(f"observation.images.{camera}", e, np.arange(n))
            assert frames.shape == (n, SIZE, SIZE, 3) and frames.dtype == np.uint8
            np.testing.assert_allclose(frames.mean(axis=(1, 2, 3)), _frames(e, c, n)[:, 0, 0, 0], atol=2.5)
    np.testing.assert_array_equal(
        ds.read_frames("video.wrist_view", 1, [4, 0]),
        ds.read_frames("observation.images.wrist_view", 1, [4, 0]),
    )
    with pytest.raises(IndexError):
        ds.read_frames("video.left_view", 0, [LENGTHS[0]])


def test_stats_from_file_and_computed(gr00t_root: Path, tmp_path: Path) -> None:
    ds = open_dataset(gr00t_root)
    full = ds.stats["observation.state"]
    np.testing.assert_allclose(ds.stats["state.base_rotation"]["mean"], full["mean"][3:7])
    np.testing.assert_allclose(ds.stats["action.control_mode"]["max"], ds.stats["action"]["max"][4:5])

    computed = open_dataset(write_gr00t_dataset(tmp_path / "nostats", with_stats=False))
    all_state = np.concatenate([_state(e, n) for e, n in enumerate(LENGTHS)])
    np.testing.assert_allclose(computed.stats["observation.state"]["mean"], all_state.mean(0), rtol=1e-6)
    np.testing.assert_allclose(computed.stats["observation.state"]["min"], all_state.min(0), rtol=1e-6)
    np.testing.assert_allclose(
        computed.stats["state.gripper_qpos"]["std"], all_state.std(0)[14:16], rtol=1e-5
    )
    assert "task_index" not in computed.stats and "next.reward" in computed.stats


def test_errors_name_file_and_key(tmp_path: Path) -> None:
    root = write_gr00t_dataset(tmp_path / "bad")
    modality = json.loads((root / "meta/modality.json").read_text())
    modality["state"]["gripper_qpos"]["end"] = 17
    (root / "meta/modality.json").write_text(json.dumps(modality))
    with pytest.raises(DatasetError, match=r"modality.json.*state.gripper_qpos.*end <= 16"):
        open_dataset(root)
    root2 = write_gr00t_dataset(tmp_path / "bad2")
    (root2 / "meta/episodes.jsonl").write_text(
        '{"episode_index": 0, "length": 11}\n{"episode_index": 1, "length": 12}\n'
    )
    with pytest.raises(DatasetError, match=r"total_frames"):
        open_dataset(root2)
    info = json.loads((root2 / "meta/info.json").read_text())
    info["codebase_version"] = "v1.6"
    (root2 / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=r"info.json.*'v1.6'.*v3.0.*v2.1"):
        open_dataset(root2)


def test_trains_two_steps_of_no_demo(gr00t_root: Path, tmp_path: Path) -> None:
    from framework.config.loader import load_experiment
    from framework.training.loop import train

    config = {
        "name": "tiny_gr00t",
        "output_dir": str(tmp_path / "outputs"),
        "backbone": {"type": "gr00t_n15", "size": "tiny", "tune_llm": True},
        "method": {"type": "no_demo"},
        "data": {
            "dataset": str(gr00t_root),
            "num_workers": 0,
            "cameras": ["observation.images.left_view", "observation.images.wrist_view"],
            "state_key": "observation.state",
            "action_key": "action",
        },
        "train": {
            "steps": 2,
            "batch_size": 2,
            "warmup_steps": 0,
            "log_every": 1,
            "checkpoint_every": 2,
            "device": "cpu",
        },
    }
    exp = tmp_path / "exp.yaml"
    exp.write_text(yaml.safe_dump(config, sort_keys=False))
    (run,) = load_experiment(exp)
    train(run, tmp_path / "run", progress=False)
    assert (tmp_path / "run/checkpoints/step_00000002/model.safetensors").is_file()
    rows = [json.loads(line) for line in (tmp_path / "run/metrics.jsonl").read_text().splitlines()]
    losses = [r["loss"] for r in rows if "loss" in r]
    assert len(losses) == 2 and all(np.isfinite(losses))


def test_cameras_are_modality_json_s_video_list(tmp_path: Path) -> None:
    """An info.json video feature without files that modality.json does not list (PickNPlace's egoview)
    is no camera: the reader, the default cameras and ``dcvla data merge`` leave it out."""
    from framework.data.merge import merge_datasets

    root = write_gr00t_dataset(tmp_path / "pnp", egoview=True)
    assert "observation.images.egoview" in json.loads((root / "meta/info.json").read_text())["features"]
    ds = open_dataset(root)
    expected = [f"observation.images.{c}" for c in CAMERAS]
    assert ds.camera_keys == expected and ds.video_keys == expected
    assert "observation.images.egoview" not in ds.features
    assert sorted(ds.episode(0).videos) == expected
    merge_datasets([root], tmp_path / "merged", vcodec="h264")
    assert LeRobotV3Dataset(tmp_path / "merged").camera_keys == expected


def test_frames_are_decoded_at_the_rows_timestamps(tmp_path: Path) -> None:
    """Timestamps from 0.05 s (one frame) with videos from 0 s: row f shows video frame f + 1."""
    root = write_gr00t_dataset(tmp_path / "late", lead_frames=1)
    ds = open_dataset(root)
    np.testing.assert_allclose(ds.frame_times(0), (1 + np.arange(LENGTHS[0])) / FPS)
    for e, n in enumerate(LENGTHS):
        frames = ds.read_frames("observation.images.left_view", e, np.arange(n))
        video = _frames(e, 0, n + 1)[:, 0, 0, 0]
        np.testing.assert_allclose(frames.mean(axis=(1, 2, 3)), video[1:], atol=2.5)
