"""The ``dcvla`` command line: exit codes and messages."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from framework.cli import main
from tests.helpers import REPO

FIXTURES = REPO.parent / "shared" / "fixtures"
GOOD = {
    "name": "cli",
    "backbone": {"type": "gr00t_n15", "size": "tiny"},
    "method": {"type": "no_demo"},
    "data": {"dataset": "somewhere"},
}


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_validate_repository_experiments(capsys) -> None:
    assert main(["validate", str(REPO / "experiments")]) == 0
    out = capsys.readouterr().out
    assert "quickstart.yaml: 5 run(s)" in out
    assert "tiny_grid/lr=0.0001,schedule=50" in out


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda d: d["backbone"].update(sizee="tiny"), ["backbone.sizee", "did you mean 'size'"]),
        (lambda d: d.update(train={"steps": "ten"}), ["train.steps", "expected int"]),
        (lambda d: d.update(train={"lrr": 0.1}), ["train.lrr", "did you mean 'lr'"]),
        (lambda d: d["method"].update(type="no_dem"), ["method.type", "did you mean 'no_demo'", "available"]),
    ],
    ids=["unknown-key", "wrong-type", "nested-unknown-key", "unknown-method"],
)
def test_validate_rejects_bad_files_with_exit_2(tmp_path, capsys, edit, expected) -> None:
    data = json.loads(json.dumps(GOOD))
    edit(data)
    path = _write(tmp_path / "bad.yaml", data)
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err
    for fragment in expected:
        assert fragment in err


def test_train_grid_file_needs_run_choice(capsys) -> None:
    assert main(["train", str(REPO / "experiments/examples/backbone_tiny_grid.yaml")]) == 2
    err = capsys.readouterr().err
    assert "declares a grid of 4 runs" in err and "tiny_grid/lr=0.0003,schedule=200" in err


def test_train_missing_dataset_exits_2(tmp_path, capsys) -> None:
    path = _write(tmp_path / "exp.yaml", {**GOOD, "data": {"dataset": str(tmp_path / "nope")}})
    assert main(["train", str(path), "--out", str(tmp_path / "run")]) == 2
    assert "not a LeRobot v3.0 dataset" in capsys.readouterr().err


def test_methods_lists_no_demo(capsys) -> None:
    assert main(["methods", "--json"]) == 0
    assert "no_demo" in {m["name"] for m in json.loads(capsys.readouterr().out)}


@pytest.mark.skipif(not FIXTURES.is_dir(), reason="shared fixtures not present")
def test_data_info_on_lerobot_fixture(capsys) -> None:
    assert main(["data", "info", str(FIXTURES / "lerobot_v30_video")]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["episodes"] == 3 and info["frames"] == 39 and info["fps"] == 20
    assert info["features"]["observation.state"]["shape"] == [9]
    assert set(info["tasks"]) == {"press the red button", "stack the blue block on the green block"}


def test_data_info_on_missing_path_exits_2(tmp_path, capsys) -> None:
    assert main(["data", "info", str(tmp_path)]) == 2
    assert str(tmp_path) in capsys.readouterr().err


def test_data_add_traces_cli(tmp_path, tiny_datasets, capsys) -> None:
    import shutil

    dataset = tmp_path / "robot"
    shutil.copytree(tiny_datasets[0], dataset)
    assert main(["data", "add-traces", str(dataset)]) == 2  # the synthetic data already has them
    assert "overwrite" in capsys.readouterr().err
    assert main(["data", "add-traces", str(dataset), "--overwrite"]) == 0
    out = capsys.readouterr().out
    assert "observation.trace.front" in out and "observation.trace_valid.side" in out
