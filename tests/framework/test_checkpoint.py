import pytest
import torch

from framework.core.errors import InvalidInputError
from framework.rundir.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint


def _save(run_dir, step, keep=2, every=None):
    model = {"w": torch.full((2, 3), float(step)), "b": torch.arange(3.0)}
    state = {"optimizer": {"step": step}}
    return save_checkpoint(run_dir, step, model, state, {"note": "x"}, keep=keep, every=every)


def _names(run_dir):
    return sorted(p.name for p in (run_dir / "checkpoints").glob("step_*"))


def test_round_trip_and_latest(tmp_path) -> None:
    _save(tmp_path, 5)
    path = _save(tmp_path, 10)
    assert latest_checkpoint(tmp_path) == path
    ckpt = load_checkpoint(tmp_path)
    assert ckpt.step == 10 and ckpt.meta["note"] == "x"
    assert torch.equal(ckpt.model["w"], torch.full((2, 3), 10.0))
    assert ckpt.training_state["optimizer"] == {"step": 10}


def test_prunes_to_keep(tmp_path) -> None:
    for step in (1, 2, 3, 4):
        _save(tmp_path, step, keep=2)
    names = sorted(p.name for p in (tmp_path / "checkpoints").glob("step_*"))
    assert names == ["step_00000003", "step_00000004"]


def test_interrupt_checkpoints_go_once_superseded_and_do_not_count_against_keep(tmp_path) -> None:
    """Every 10 steps, keep 2: SIGTERMs at 23 and 27 must not push step 20 out (a learning curve's point)."""
    for step in (10, 20, 23):
        _save(tmp_path, step, keep=2, every=10)
    assert _names(tmp_path) == ["step_00000010", "step_00000020", "step_00000023"]  # 23: the latest
    _save(tmp_path, 27, keep=2, every=10)  # stopped again before the next interval
    assert _names(tmp_path) == ["step_00000010", "step_00000020", "step_00000027"]
    _save(tmp_path, 30, keep=2, every=10)
    assert _names(tmp_path) == ["step_00000020", "step_00000030"]
    assert latest_checkpoint(tmp_path).name == "step_00000030"
    _save(tmp_path, 35, keep=1, every=10)  # the newest regular one and the latest (a run's last step)
    assert _names(tmp_path) == ["step_00000030", "step_00000035"]
    _save(tmp_path, 40, keep=1, every=10)
    assert _names(tmp_path) == ["step_00000040"]


def test_failed_write_keeps_previous_checkpoint(tmp_path, monkeypatch) -> None:
    good = _save(tmp_path, 1)

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken)
    with pytest.raises(OSError, match="disk full"):
        _save(tmp_path, 2)
    assert latest_checkpoint(tmp_path) == good
    assert not list((tmp_path / "checkpoints").glob(".step_*")), "temporary directory left behind"
    assert not (tmp_path / "checkpoints" / "step_00000002").exists()


def test_stale_latest_pointer_falls_back_to_newest_complete(tmp_path) -> None:
    good = _save(tmp_path, 3)
    (tmp_path / "checkpoints" / "latest").write_text("step_00000099\n")
    assert latest_checkpoint(tmp_path) == good


def test_missing_checkpoint_is_invalid_input(tmp_path) -> None:
    with pytest.raises(InvalidInputError, match="no checkpoint found"):
        load_checkpoint(tmp_path)
    _save(tmp_path, 1)
    (tmp_path / "checkpoints" / "step_00000001" / "meta.json").write_text("{not json")
    with pytest.raises(InvalidInputError):
        load_checkpoint(tmp_path / "checkpoints" / "step_00000001")
