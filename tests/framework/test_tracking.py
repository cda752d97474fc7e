"""Experiment tracking (train.loggers): TensorBoard and offline W&B files read back, offline by default."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml

from framework.config.loader import load_experiment
from framework.training.loop import train
from tests.framework.tracking_helpers import tensorboard_events, wandb_run
from tests.helpers import write_experiment


@pytest.fixture
def offline_wandb(tmp_path, monkeypatch) -> Path:
    """W&B kept off the network and out of the home directory: offline, every folder under tmp_path."""
    home = tmp_path / "home"
    home.mkdir()
    for name in ("WANDB_API_KEY", "WANDB_BASE_URL", "WANDB_PROJECT", "WANDB_ENTITY", "WANDB_RUN_ID"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("NETRC", str(home / ".netrc"))
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    for name in ("WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR", "WANDB_ARTIFACT_DIR"):
        monkeypatch.setenv(name, str(home / name.lower()))
    return home


def _jsonl(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_training_logs_to_tensorboard_and_offline_wandb(tmp_path, tiny_datasets, offline_wandb) -> None:
    exp = write_experiment(
        tmp_path / "exp.yaml", tiny_datasets, steps=6, log_every=2, loggers=["tensorboard", "wandb"]
    )
    (run,) = load_experiment(exp)
    assert run.config.train.loggers == ["jsonl", "tensorboard", "wandb"]  # jsonl added, first
    run_dir = tmp_path / "run"
    train(run, run_dir, progress=False)

    lines = _jsonl(run_dir)
    assert [r["step"] for r in lines] == [2, 4, 6]
    keys = {k for r in lines for k in r} - {"step", "time"}
    assert {"loss", "loss/act", "lr", "grad_norm", "samples_per_s"} <= keys

    # TensorBoard: every jsonl scalar at the same steps with the same values (float32 in the event file)
    events = tensorboard_events(run_dir / "tensorboard")
    assert keys <= set(events.Tags()["scalars"])
    for key in keys:
        logged = {e.step: e.value for e in events.Scalars(key)}
        expected = {r["step"]: r[key] for r in lines if r[key] is not None}
        assert logged.keys() == expected.keys(), key
        for step, value in expected.items():
            assert math.isclose(logged[step], value, rel_tol=1e-6), (key, step)
    # the config: as YAML text and as hparams (train.lr is 1e-3 in the experiment file)
    text = events.Tensors("config/text_summary")[0].tensor_proto.string_val[0].decode()
    assert yaml.safe_load(text.removeprefix("```yaml\n").removesuffix("```"))["train"]["lr"] == 1e-3
    from tensorboard.plugins.hparams import plugin_data_pb2

    content = events.PluginTagToContent("hparams")
    starts = [plugin_data_pb2.HParamsPluginData.FromString(c).session_start_info for c in content.values()]
    hparams = {k: v for s in starts for k, v in s.hparams.items()}
    assert hparams["train.lr"].number_value == 1e-3 and hparams["name"].string_value == "tiny"

    # W&B: one offline train run with the resolved config and every jsonl row in its history
    (wb,) = wandb_run(run_dir).values()
    assert wb["job_type"] == "train" and wb["name"] == "tiny"
    assert wb["config"]["train"]["lr"] == 1e-3 and wb["config"]["train"]["loggers"] == [
        "jsonl",
        "tensorboard",
        "wandb",
    ]
    assert wb["config"]["backbone"]["size"] == "tiny"
    history = {row["_step"]: row for row in wb["history"]}
    assert sorted(history) == [2, 4, 6]
    for r in lines:
        for key in keys:
            if r[key] is not None:
                assert math.isclose(history[r["step"]][key], r[key], rel_tol=1e-12), (key, r["step"])
