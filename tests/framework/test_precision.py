"""``train.mixed_precision``: ``auto`` resolves by the hardware; bf16 on an emulating CPU warns."""

from __future__ import annotations

import json
import logging

import pytest
import torch

from framework.config.loader import load_experiment
from framework.core.device import resolve_auto_device
from framework.training import precision
from framework.training.loop import train
from tests.helpers import write_experiment


@pytest.fixture
def cpu_bf16(monkeypatch):
    """Set what the CPU reports: ``cpu_bf16(True)`` for AMX/AVX512-BF16, ``cpu_bf16(False)`` for AVX2 only."""

    def set_native(native: bool) -> None:
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: native)
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)

    return set_native


@pytest.mark.parametrize(
    ("setting", "native", "expected"),
    [
        ("no", True, "no"),
        ("no", False, "no"),
        ("bf16", True, "bf16"),
        ("bf16", False, "bf16"),  # asked for explicitly: kept, with a warning (below)
        ("auto", True, "bf16"),
        ("auto", False, "no"),
    ],
)
def test_resolve_on_cpu(cpu_bf16, setting, native, expected) -> None:
    cpu_bf16(native)
    assert precision.resolve_mixed_precision(setting, "cpu") == expected


def test_avx512_bf16_alone_counts_as_native(monkeypatch) -> None:
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: True)
    assert precision.resolve_mixed_precision("auto", "cpu") == "bf16"


def test_explicit_bf16_on_an_emulating_cpu_warns(cpu_bf16, caplog) -> None:
    cpu_bf16(False)
    with caplog.at_level(logging.WARNING, logger=precision.__name__):
        precision.resolve_mixed_precision("bf16", "cpu")
    assert any("emulated" in r.getMessage() and "auto" in r.getMessage() for r in caplog.records)
    caplog.clear()
    cpu_bf16(True)
    with caplog.at_level(logging.WARNING, logger=precision.__name__):
        precision.resolve_mixed_precision("bf16", "cpu")
    assert not caplog.records


def test_cuda_follows_the_gpu(monkeypatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: False)  # e.g. a V100
    assert precision.resolve_mixed_precision("auto", "cuda") == "no"
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: True)
    assert precision.resolve_mixed_precision("auto", "cuda") == "bf16"
    assert resolve_auto_device("auto") == "cuda"
    assert resolve_auto_device("cpu") == "cpu"


def test_unknown_setting_is_refused() -> None:
    with pytest.raises(ValueError, match=r"train\.mixed_precision.*'fp16'"):
        precision.resolve_mixed_precision("fp16", "cpu")


@pytest.mark.parametrize(("native", "expected"), [(False, "no"), (True, "bf16")])
def test_training_records_what_auto_resolved_to(tmp_path, tiny_datasets, cpu_bf16, native, expected) -> None:
    cpu_bf16(native)
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=2, checkpoint_every=1000)
    (run,) = load_experiment(exp, ["train.mixed_precision=auto", "train.device=cpu"])
    result = train(run, tmp_path / "run", progress=False)
    meta = json.loads((result.checkpoint / "meta.json").read_text())
    assert meta["mixed_precision"] == expected
