"""Damaged datasets through the CLI: exit code 2 and a message naming the file (and episode), no traceback.

``test_data_corrupt.py`` checks the reader's exceptions on the lerobot-written fixtures; here the same
kinds of damage (and wrong column types) go through ``dcvla train`` and ``dcvla data info`` on a copy of
a synthetic dataset with mp4 cameras, with frames decoded in the main process and in a worker process.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from framework.cli import main
from framework.data.synthetic import write_synthetic_dataset
from framework.data.synthetic.config import SyntheticDataConfig
from tests.helpers import write_experiment

DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"
VIDEO = "videos/observation.images.front/chunk-000/file-000.mp4"


@pytest.fixture(scope="module")
def video_datasets(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The ``tiny_datasets`` layout (2 tasks x 2 episodes, 32x32) with mp4 cameras."""
    root = tmp_path_factory.mktemp("video_data")
    config = SyntheticDataConfig(
        num_tasks=2, episodes_per_task=2, min_length=16, max_length=20, image_size=32, use_videos=True
    )
    write_synthetic_dataset(root / "robot", config, demo_root=root / "demo")
    return root


def _truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def _set_column(path: Path, name: str, values: Callable[[pa.Table], pa.Array] | None) -> None:
    """Replace column ``name`` of a parquet file with ``values(table)``, or drop it (None)."""
    table = pq.read_table(path)
    i = table.column_names.index(name)
    table = table.remove_column(i) if values is None else table.set_column(i, name, values(table))
    pq.write_table(table, path)


def _shorten_episode(root: Path) -> None:
    """meta/episodes says episode 1 has 3 frames fewer (index ranges and totals kept consistent)."""
    path = root / EPISODES
    table = pq.read_table(path)
    for name in ("length", "dataset_to_index"):
        values = table.column(name).to_pylist()
        values[1] -= 3
        if name == "dataset_to_index":
            values[2:] = [v - 3 for v in values[2:]]
        table = table.set_column(table.column_names.index(name), name, pa.array(values, pa.int64()))
    starts = table.column("dataset_from_index").to_pylist()
    starts[2:] = [v - 3 for v in starts[2:]]
    table = table.set_column(
        table.column_names.index("dataset_from_index"), "dataset_from_index", pa.array(starts, pa.int64())
    )
    pq.write_table(table, path)
    info = json.loads((root / "meta/info.json").read_text())
    info["total_frames"] -= 3
    (root / "meta/info.json").write_text(json.dumps(info))


def _strings(name: str) -> Callable[[pa.Table], pa.Array]:
    return lambda table: pa.array([str(v) for v in table.column(name).to_pylist()])


def _short_rows(table: pa.Table) -> pa.Array:
    return pa.array([v[:3] for v in table.column("action").to_pylist()], pa.list_(pa.float32()))


# name -> (damage applied to the robot dataset root, file named in the message, text in the message)
CASES: dict[str, tuple[Callable[[Path], None], str, str]] = {
    "truncated_mp4": (lambda r: _truncate(r / VIDEO), VIDEO, "observation.images.front"),
    "garbage_mp4": (lambda r: (r / VIDEO).write_bytes(b"\0" * 4096), VIDEO, "cannot open video"),
    "truncated_parquet": (lambda r: _truncate(r / DATA), DATA, "truncated or corrupt"),
    "string_action": (lambda r: _set_column(r / DATA, "action", _strings("action")), DATA, "'action'"),
    "short_action_rows": (lambda r: _set_column(r / DATA, "action", _short_rows), DATA, "shape (3,)"),
    "missing_state": (lambda r: _set_column(r / DATA, "observation.state", None), DATA, "missing"),
    "malformed_info": (
        lambda r: (r / "meta/info.json").write_text('{"codebase_version": "v3.0", "fps": '),
        "meta/info.json",
        "malformed JSON",
    ),
    "info_not_object": (lambda r: (r / "meta/info.json").write_text("[1, 2]"), "meta/info.json", "v3.0"),
    "episode_lengths": (_shorten_episode, DATA, "episode 1: meta/episodes gives"),
}


def _damaged_copy(video_datasets: Path, tmp_path: Path, case: str) -> tuple[Path, Path]:
    shutil.copytree(video_datasets, tmp_path / "d")
    damage, _, _ = CASES[case]
    damage(tmp_path / "d" / "robot")
    return tmp_path / "d" / "robot", tmp_path / "d" / "demo"


def _check_reported(capsys: pytest.CaptureFixture, code: int, case: str) -> str:
    _, rel, text = CASES[case]
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and err.startswith("error: "), err
    assert rel in err and text in err, err
    return err


@pytest.mark.parametrize("case", sorted(CASES))
def test_data_info_reports_damage(video_datasets, tmp_path, capsys, case) -> None:
    robot, _ = _damaged_copy(video_datasets, tmp_path, case)
    _check_reported(capsys, main(["data", "info", str(robot)]), case)


@pytest.mark.parametrize(
    ("case", "workers"),
    [(c, 0) for c in sorted(CASES)] + [("truncated_mp4", 1), ("short_action_rows", 1)],
)
def test_train_reports_damage(video_datasets, tmp_path, capsys, case, workers) -> None:
    datasets = _damaged_copy(video_datasets, tmp_path, case)
    exp = write_experiment(tmp_path / "exp.yaml", datasets, steps=2)
    config = yaml.safe_load(exp.read_text())
    config["data"]["num_workers"] = workers
    exp.write_text(yaml.safe_dump(config))
    code = main(["train", str(exp), "--out", str(tmp_path / "run"), "--no-progress"])
    err = _check_reported(capsys, code, case)
    if case == "truncated_mp4":
        assert "episode " in err  # which episode's frames could not be read


def test_undamaged_copy_trains(video_datasets, tmp_path, capsys) -> None:
    """The control: the same copy, undamaged, trains and summarizes."""
    shutil.copytree(video_datasets, tmp_path / "d")
    assert main(["data", "info", str(tmp_path / "d/robot")]) == 0
    exp = write_experiment(tmp_path / "exp.yaml", (tmp_path / "d/robot", tmp_path / "d/demo"), steps=2)
    assert main(["train", str(exp), "--out", str(tmp_path / "run"), "--no-progress"]) == 0
