"""Evaluation bookkeeping without a simulator: records, settings, summary, camera checks, seeds."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from framework.benchmarks.tabletop.benchmark import TabletopBenchmarkConfig
from framework.core.benchmark import noise_seed
from framework.core.errors import InvalidInputError
from framework.evaluation import records as rec

RECORD = {
    "task": "t",
    "seed": 7,
    "seed_index": 0,
    "demos": "cross",
    "success": True,
    "steps": 3,
    "wall_s": 0.5,
}
SETTINGS = {"checkpoint_step": 4, "demos": "cross", "tasks": ["t", "u"], "episodes": None, "seed": 0}


def test_records_survive_a_half_written_line(tmp_path: Path) -> None:
    path = tmp_path / "episodes.jsonl"
    writer = rec.RecordWriter(path)
    writer.write({**RECORD, "failure": None})
    writer.write({**RECORD, "seed_index": 1, "success": False, "failure": "timeout"})
    writer.close()
    whole = path.read_bytes()
    path.write_bytes(whole + b'{"task": "t", "se')
    assert [r["seed_index"] for r in rec.read_records(path)] == [0, 1]
    assert path.read_bytes() == whole  # truncated back to the last whole line
    path.write_bytes(whole + b"not json\n")
    with pytest.raises(InvalidInputError, match="line 3 is not JSON"):
        rec.read_records(path)
    path.write_bytes(b'{"task": "t"}\n')
    with pytest.raises(InvalidInputError, match="lacks"):
        rec.read_records(path)
    assert rec.read_records(tmp_path / "missing.jsonl") == []


def test_settings_resume_refuse_and_overwrite(tmp_path: Path) -> None:
    eval_dir = tmp_path / "eval"
    rec.check_settings(eval_dir, SETTINGS, overwrite=False)
    (eval_dir / rec.EPISODES).write_text(json.dumps({**RECORD, "failure": None}) + "\n")
    rec.check_settings(eval_dir, SETTINGS, overwrite=False)  # same settings: resume, records kept
    assert (eval_dir / rec.EPISODES).is_file()
    changed = {**SETTINGS, "demos": "same"}
    with pytest.raises(InvalidInputError, match=r"demos: 'cross' -> 'same'.*--overwrite"):
        rec.check_settings(eval_dir, changed, overwrite=False)
    rec.check_settings(eval_dir, changed, overwrite=True)
    assert not (eval_dir / rec.EPISODES).exists()
    assert json.loads((eval_dir / rec.SETTINGS).read_text()) == changed


def test_summary_shape_and_failure_kinds(tmp_path: Path) -> None:
    records = [
        {**RECORD, "failure": None},
        {**RECORD, "seed_index": 1, "success": False, "failure": "timeout"},
        {**RECORD, "seed_index": 2, "success": False, "failure": "error: RuntimeError: bad: qacc"},
    ]
    records.append({**RECORD, "task": "s", "split": "seen", "success": True, "failure": None})
    summary = rec.summarize(tmp_path, SETTINGS, ["t", "u", "s"], records, complete=False)
    assert summary == {
        "run_dir": str(tmp_path),
        "checkpoint_step": 4,
        "demos": "cross",
        "complete": False,
        "settings": SETTINGS,
        "episodes": 4,
        "successes": 2,
        "tasks": {
            "t": {
                "split": "unseen",
                "episodes": 3,
                "successes": 1,
                "success_rate": 1 / 3,
                "failures": {"timeout": 1, "error: RuntimeError": 1},
            },
            "u": {"split": "unseen", "episodes": 0, "successes": 0, "success_rate": None, "failures": {}},
            "s": {"split": "seen", "episodes": 1, "successes": 1, "success_rate": 1.0, "failures": {}},
        },
        "splits": {  # seen first; a record without a split (written before splits existed) is unseen
            "seen": {"tasks": ["s"], "episodes": 1, "successes": 1, "success_rate": 1.0},
            "unseen": {"tasks": ["t", "u"], "episodes": 3, "successes": 1, "success_rate": 1 / 3},
        },
    }
    path = rec.write_summary(tmp_path, summary)
    assert json.loads(path.read_text()) == summary


def test_policy_cameras_map_to_env_cameras(tmp_path: Path) -> None:
    env_cameras = TabletopBenchmarkConfig().build(tmp_path).env_cameras
    cams = ["observation.images.front", "observation.images.wrist"]
    assert env_cameras(cams, tmp_path) == ("front", "wrist")
    with pytest.raises(InvalidInputError, match=r"observation.images.top.*front, side, wrist"):
        env_cameras(["observation.images.top", "observation.images.side"], tmp_path)


def test_episode_noise_seeds_are_pure_and_distinct() -> None:
    a = noise_seed(11, "press_button", 0)
    assert a == noise_seed(11, "press_button", 0)
    assert (
        len(
            {
                a,
                noise_seed(12, "press_button", 0),
                noise_seed(11, "pick_cup", 0),
                noise_seed(11, "press_button", 1),
            }
        )
        == 4
    )


def test_cli_reports_bad_options_and_missing_runs(tmp_path: Path, capsys) -> None:
    from framework.cli import main

    assert main(["eval", str(tmp_path), "--executed-steps", "0", "--no-progress"]) == 2
    assert "--executed-steps: Input should be greater than or equal to 1 (got 0)" in capsys.readouterr().err
    assert main(["eval", str(tmp_path / "nope"), "--no-progress"]) == 2
    assert "not a run directory (no config.yaml)" in capsys.readouterr().err
