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


def _jsonl(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_training_logs_to_tensorboard_and_offline_wandb(tmp_path, tiny_datasets, offline_wandb) -> None:
    exp = write_experiment(
        tmp_path / "exp.yaml", tiny_datasets, steps=4, log_every=2, loggers=["tensorboard", "wandb"]
    )
    (run,) = load_experiment(exp)
    assert run.config.train.loggers == ["jsonl", "tensorboard", "wandb"]  # jsonl added, first
    run_dir = tmp_path / "run"
    train(run, run_dir, progress=False)

    lines = _jsonl(run_dir)
    assert [r["step"] for r in lines] == [2, 4]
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
    assert sorted(history) == [2, 4]
    for r in lines:
        for key in keys:
            if r[key] is not None:
                assert math.isclose(history[r["step"]][key], r[key], rel_tol=1e-12), (key, r["step"])

    # other loggers do not make it another run: the finished run is recognised, not refused or retrained
    (plain,) = load_experiment(exp, ["train.loggers=[jsonl]"])
    assert train(plain, run_dir, progress=False).step == 4 and _jsonl(run_dir) == lines


def test_loggers_resolve_with_jsonl_first_and_refuse_repeats_and_unknown_names() -> None:
    from pydantic import ValidationError

    from framework.config.schema import TrainConfig
    from framework.core.errors import InvalidInputError
    from framework.rundir.trackers import check_names

    assert TrainConfig().loggers == ["jsonl"]
    assert TrainConfig(loggers=["wandb", "jsonl", "tensorboard"]).loggers == ["jsonl", "wandb", "tensorboard"]
    with pytest.raises(ValidationError, match="wandb listed more than once"):
        TrainConfig(loggers=["wandb", "wandb"])
    with pytest.raises(ValidationError, match="'jsonl', 'tensorboard' or 'wandb'"):
        TrainConfig(loggers=["mlflow"])
    assert check_names(["tensorboard"], "--loggers") == ["jsonl", "tensorboard"]
    with pytest.raises(InvalidInputError, match="--loggers: unknown logger 'mlflow'"):
        check_names(["mlflow"], "--loggers")


def test_wandb_runs_offline_unless_an_api_key_is_set(tmp_path, monkeypatch) -> None:
    from framework.rundir.trackers.wandb_tracker import default_mode

    for name in ("WANDB_API_KEY", "WANDB_MODE", "WANDB_BASE_URL"):
        monkeypatch.delenv(name, raising=False)
    netrc = tmp_path / "netrc"
    monkeypatch.setenv("NETRC", str(netrc))
    assert default_mode() == "offline"  # no key, no netrc file
    netrc.write_text("machine example.org login user password secret\n")
    assert default_mode() == "offline"  # a netrc entry for another host
    netrc.write_text("machine api.wandb.ai login user password 0123abcd\n")
    assert default_mode() == "online"  # `wandb login` writes this entry
    monkeypatch.setenv("WANDB_BASE_URL", "https://wandb.example.org")
    assert default_mode() == "offline"  # a self-hosted server: the entry must name its host
    monkeypatch.setenv("WANDB_API_KEY", "0123abcd")
    assert default_mode() == "online"
    monkeypatch.setenv("WANDB_MODE", "disabled")
    assert default_mode() is None  # WANDB_MODE decides (wandb reads it)


@pytest.mark.parametrize(
    ("logger", "module"), [("wandb", "wandb"), ("tensorboard", "torch.utils.tensorboard")]
)
def test_a_missing_extra_is_named(tmp_path, monkeypatch, logger, module) -> None:
    import sys

    from framework.core.errors import InvalidInputError
    from framework.rundir.trackers import build_trackers

    monkeypatch.setitem(sys.modules, module, None)  # `import` raises ImportError
    with pytest.raises(
        InvalidInputError, match=rf"{logger} needs the `track` extra: pip install 'dcvla\[track\]'"
    ):
        build_trackers([logger], tmp_path, "x", "train", tmp_path / "metrics.jsonl")


def test_pretraining_logs_its_losses_and_options(tmp_path, offline_wandb) -> None:
    import torch
    from torch import nn

    from framework.training.pretrain import PretrainRun

    torch.manual_seed(0)
    model = nn.Linear(2, 1)
    optimizer = torch.optim.SGD(model.parameters(), lr=0.1)
    options = {"lr": 0.1, "size": "tiny"}
    out = tmp_path / "laq"
    run = PretrainRun(
        out, options, {"m": model}, optimizer, [], 10, resume=False, loggers=["tensorboard", "wandb"]
    )

    def steps(on_step):
        for step in range(1, 4):
            loss = model(torch.ones(1, 2)).pow(2).sum()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            on_step(step, {"loss/x": float(loss.detach())})

    run.run(steps, 3)
    lines = _jsonl(out)
    assert [r["step"] for r in lines] == [1, 2, 3]
    events = tensorboard_events(out / "tensorboard")
    logged = [(e.step, e.value) for e in events.Scalars("loss/x")]
    assert [s for s, _ in logged] == [1, 2, 3]
    assert all(math.isclose(v, r["loss/x"], rel_tol=1e-6) for (_, v), r in zip(logged, lines, strict=True))
    (wb,) = wandb_run(out).values()
    assert wb["job_type"] == "pretrain" and wb["name"] == "laq" and wb["config"] == options
    assert [(row["_step"], row["loss/x"]) for row in wb["history"]] == [
        (r["step"], r["loss/x"]) for r in lines
    ]


def test_pretrain_commands_take_loggers_that_a_resume_may_change() -> None:
    from framework.cli import build_parser
    from framework.training.cli import _pretrain_options

    parser = build_parser()
    laq = parser.parse_args(["pretrain", "laq", "ds", "--loggers", "tensorboard", "wandb"])
    assert laq.loggers == ["tensorboard", "wandb"]
    isd = parser.parse_args(["pretrain", "uniskill-isd", "a", "b"])
    assert isd.loggers == ["jsonl"]
    assert "loggers" not in _pretrain_options(laq)  # not among the options a resumed run must repeat
    with pytest.raises(SystemExit):
        parser.parse_args(["pretrain", "laq", "ds", "--loggers", "mlflow"])
