"""The benches' ``--quick`` runs through ``dcvla`` and the GPU check's dry run write their JSON figures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from framework.bench import gpu_check
from framework.cli import main
from framework.registry import METHODS

PAIR = ["no_demo", "seetraceact"]  # the ratios the targets are about; every method runs in the slow test


FAST = ["--warmup", "1", "--iters", "2"]  # the --quick sizes with fewer rounds (the ratios are not checked)


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One work directory for the module: the synthetic dataset and demo features are written once."""
    return tmp_path_factory.mktemp("bench_work")


def _bench(tmp_path: Path, work: Path, bench: str, *extra: str) -> dict:
    out = tmp_path / f"{bench}.json"
    assert main(["bench", bench, "--quick", "--out", str(out), "--work-dir", str(work), *FAST, *extra]) == 0
    payload = json.loads(out.read_text())
    assert payload["bench"] == bench and "machine" in payload and "targets" in payload
    return payload


def _positive(*values: float) -> None:
    assert all(isinstance(v, float) and v > 0 for v in values), values


def test_bench_train_quick(tmp_path: Path, work: Path) -> None:
    payload = _bench(tmp_path, work, "train", "--methods", *PAIR)
    assert list(payload["methods"]) == PAIR
    _positive(payload["matmul_peak"]["bf16_flops_per_s"])
    for result in payload["methods"].values():
        for precision in ("fp32", "bf16"):
            r = result[precision]
            _positive(r["step_s"], r["samples_per_s"], r["step_over_no_demo"], r["peak_memory"]["rss_mib"])
        _positive(result["bf16_speedup"], result["mfu"], float(result["flops_per_step"]))
    assert payload["methods"]["no_demo"]["bf16"]["step_over_no_demo"] == 1.0


@pytest.mark.slow
def test_bench_train_quick_every_method(tmp_path: Path, work: Path) -> None:
    payload = _bench(tmp_path, work, "train")
    assert sorted(payload["methods"]) == sorted(METHODS.names())


def test_bench_infer_quick(tmp_path: Path, work: Path) -> None:
    payload = _bench(tmp_path, work, "infer", "--methods", *PAIR)
    for result in payload["methods"].values():
        _positive(result["cached_ms"], result["recomputed_ms"], result["cached_over_no_demo"])


@pytest.mark.slow  # DataLoader worker processes start torch: ~25 s on a loaded 2-core machine
def test_bench_data_quick(tmp_path: Path, work: Path) -> None:
    payload = _bench(tmp_path, work, "data", "--batches", "4", "--methods", "seetraceact")
    for result in payload["methods"].values():
        _positive(result["loader_samples_per_s"], result["loader_over_step"])
    cache = payload["methods"]["seetraceact"]["demo_cache"]
    _positive(cache["miss_ms"], cache["hit_ms"])


def test_gpu_check_dry_run(tmp_path: Path, work: Path) -> None:
    out = tmp_path / "gpu_check.json"
    assert gpu_check.main(["--dry-run", "--out", str(out), "--work-dir", str(work)]) == 0
    payload = json.loads(out.read_text())
    assert payload["dry_run"] and payload["anchor_gr00t_n15_h100"]["chunk_ms"] == 47.88
    autocast = payload["inference"]["autocast"]
    _positive(autocast["chunk_ms"], autocast["vlm_ms"], autocast["action_expert_pass_ms"])
    assert "bf16_weights" in payload["inference"]  # figures or the error of that dtype path
    _positive(payload["training"]["samples_per_s"])


def test_gpu_check_script_calls_the_module() -> None:
    script = Path(__file__).resolve().parents[2] / "scripts" / "gpu_check.sh"
    assert "-m framework.bench.gpu_check" in script.read_text()


@pytest.mark.slow  # generates a small tabletop benchmark (~45 s) and starts worker processes
def test_bench_eval_quick(tmp_path: Path) -> None:
    out = tmp_path / "eval.json"
    assert main(["bench", "eval", "--quick", "--work-dir", str(tmp_path / "work"), "--out", str(out)]) == 0
    payload = json.loads(out.read_text())
    assert set(payload["workers"]) == {"1", "2"} and payload["speedup"] > 0
    for figures in payload["workers"].values():
        assert figures["steps"] == 2 * 16 and figures["steps_per_s"] > 0 and figures["round_s"] > 0
