"""The benches' ``--quick`` runs through ``dcvla`` and the GPU check's dry run write their JSON figures."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from framework.cli import main
from framework.core.registry import METHODS
from framework.perf import gpu_check
from framework.serving.openpi_env import OPENPI_CLIENT, VENV, NoNetworkError, openpi_client_python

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
    weights = payload["inference"]["bf16_weights"]  # framework.inference.precision: runs on CPU too
    assert "error" not in weights, weights
    _positive(weights["chunk_ms"], weights["vlm_ms"], weights["action_expert_pass_ms"])
    _positive(payload["training"]["samples_per_s"])


def test_gpu_check_script_calls_the_module() -> None:
    script = Path(__file__).resolve().parents[2] / "scripts" / "gpu_check.sh"
    assert "-m framework.perf.gpu_check" in script.read_text()


@pytest.mark.slow  # generates a small tabletop benchmark (~45 s) and starts worker processes
def test_bench_eval_quick(tmp_path: Path) -> None:
    out = tmp_path / "eval.json"
    args = ["--eval-seeds", "3", "--max-steps", "12", "--work-dir", str(tmp_path / "work"), "--out", str(out)]
    assert main(["bench", "eval", "--quick", *args]) == 0
    payload = json.loads(out.read_text())
    assert set(payload["workers"]) == {"1", "2"} and payload["speedup"] > 0
    assert (payload["config"]["eval_seeds"], payload["config"]["max_steps"]) == (3, 12)
    for figures in payload["workers"].values():  # an untrained policy runs every episode to the limit
        assert figures["steps"] == 3 * 12 and figures["steps_per_s"] > 0 and figures["round_s"] > 0


def _finite(*values: float) -> None:
    assert all(isinstance(v, float) and math.isfinite(v) for v in values), values


def test_bench_serve_quick(tmp_path: Path, work: Path) -> None:
    try:
        openpi_client_python()
    except NoNetworkError as exc:
        pytest.skip(f"openpi-client could not be installed (no network): {exc}")
    payload = _bench(tmp_path, work, "serve", "--methods", *PAIR, "--clients", "2", "--requests", "3")
    cfg = payload["config"]
    calls, clients, requests, iters = cfg["calls"], cfg["clients"], cfg["requests"], cfg["iters"]
    assert list(payload["methods"]) == PAIR and (clients, requests, iters) == (2, 3, 2)
    assert payload["client"]["numpy"].startswith("1.")  # the client ran in openpi-client's numpy<2 venv
    for i, (name, result) in enumerate(payload["methods"].items()):
        assert result["action_shape"] == [16, 7], name  # tiny backbone: H = 16; synthetic actions: A = 7
        assert result["client_action_shapes"] == [[16, 7]] and result["client_action_dtypes"] == ["float32"]
        assert result["client_actions_finite"] is True
        rounds = iters + cfg["warmup"] * (3 if i == 0 else 1)  # the first method warms up three times
        assert result["client_replies"] == rounds * (calls + clients * requests)
        latency = result["latency"]
        for variant in ("in_process", "in_process_codec", "client"):
            figures = latency[variant]
            _positive(figures["median_ms"], figures["p90_ms"])
            assert figures["p90_ms"] >= figures["median_ms"] and figures["n"] == iters * calls
        _positive(latency["server_total_ms"], latency["client_over_in_process"])
        _finite(latency["overhead_ms"])  # client - in_process: may be negative on a noisy machine
        assert latency["overhead_ms"] == pytest.approx(
            latency["client"]["median_ms"] - latency["in_process"]["median_ms"]
        )
        throughput = result["throughput"]
        _positive(
            throughput["in_process_sequential_rps"],
            throughput["in_process_batched_rps"],
            throughput["server_rps"],
            throughput["server_over_sequential"],
            throughput["server_over_batched"],
            throughput["latency_under_load"]["median_ms"],
        )
        assert 1 <= throughput["mean_batch_size"] <= clients
        assert (
            sum(int(size) * n for size, n in throughput["batch_sizes"].items()) == rounds * clients * requests
        )
        assert throughput["latency_under_load"]["n"] == iters * clients * requests


def test_bench_serve_without_openpi_client_says_how_to_make_it(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture, tmp_path: Path
) -> None:
    from framework.perf import openpi_clients

    def offline() -> Path:
        raise NoNetworkError("pip install openpi-client==0.1.2 could not reach a package index")

    monkeypatch.setattr(openpi_clients, "openpi_client_python", offline)
    assert main(["bench", "serve", "--quick", "--work-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert OPENPI_CLIENT in err and str(VENV) in err and "openpi_client_python" in err
    assert not any(tmp_path.iterdir())  # failed before building anything


def test_bench_profile_quick(tmp_path: Path, work: Path) -> None:
    out = tmp_path / "profile.json"
    argv = ["bench", "profile", "--quick", "--method", "seetraceact", "--steps", "1", "--rows", "10"]
    assert main([*argv, "--out", str(out), "--work-dir", str(work)]) == 0
    payload = json.loads(out.read_text())
    assert payload["bench"] == "profile" and payload["config"]["size"] == "tiny"
    assert len(payload["ops"]) == 10
    _positive(*payload["total_self_ms"].values())
    ops = {row["op"] for row in payload["ops"]}
    assert ops & {"aten::mm", "aten::addmm", "aten::bmm"}  # the linears show up among the largest
    larger = [max(row["fp32"]["ms"], row["bf16"]["ms"]) for row in payload["ops"]]
    assert larger == sorted(larger, reverse=True)
