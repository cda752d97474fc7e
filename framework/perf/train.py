"""``dcvla bench train``: samples/s and peak memory of one training step per method, fp32 and bf16.

Every registered method is built at one backbone size and timed on one fixed batch from the training
pipeline (cached demo features included), with the training loop's AdamW (fused): forward under autocast,
backward, optimizer step; warm-up steps are excluded and the median of the timed steps is reported.
Ratios: bf16 over fp32 per method, each method over ``no_demo`` (from a second pass in which each
method's steps and ``no_demo``'s share the same rounds), and model FLOP/s (``FlopCounterMode``
over one forward + backward) over the bf16 matmul peak measured in the same run.
"""

from __future__ import annotations

import contextlib
import gc
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import torch

from framework.perf.flops import count_flops, matmul_peak
from framework.perf.measure import interleaved_times, peak_memory, ratio, reset_peak_memory
from framework.perf.setup import (
    BASELINE,
    FULL_DATA,
    QUICK_DATA,
    FromSizes,
    Subject,
    baseline_first,
    build_subject,
    experiment,
    method_section,
)

PRECISIONS = ("fp32", "bf16")
TARGETS = {"bf16_speedup": 2.0, "step_over_no_demo_seetraceact": 1.25, "mfu": 0.30}


@dataclass(frozen=True)
class TrainBenchConfig(FromSizes):
    """Sizes of one ``bench train`` run.

    Attributes:
        methods: Methods to bench (None: every registered method).
        size: Backbone size preset.
        batch_size: Samples per step.
        warmup: Untimed steps per precision.
        iters: Timed steps per precision (median reported).
        matmul_n: Side of the peak-matmul probe.
        device: ``cpu`` or ``cuda``.
        quick: Tiny dataset (PNG frames) instead of the mp4 one.
    """

    methods: tuple[str, ...] | None = None
    size: str = "small"
    batch_size: int = 8
    warmup: int = 2
    iters: int = 5
    matmul_n: int = 1024
    device: str = "cpu"
    quick: bool = False

    # --quick: tiny backbone, batch 2, 2 warm-up + 3 timed steps per precision
    QUICK_SIZES: ClassVar[dict[str, Any]] = {
        "size": "tiny",
        "batch_size": 2,
        "warmup": 2,
        "iters": 3,
        "matmul_n": 256,
    }


def autocast(precision: str, device: torch.device | str) -> contextlib.AbstractContextManager:
    """bf16 autocast for ``"bf16"`` (as accelerate's ``mixed_precision: bf16``), nothing for ``"fp32"``."""
    if precision == "bf16":
        return torch.autocast(torch.device(device).type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def make_step(subject: Subject, precision: str) -> Any:
    """A closure running one training step (forward, backward, AdamW step) on the subject's batch."""
    from framework.training.loop import make_optimizer

    policy = subject.policy
    policy.train()
    optimizer = make_optimizer(policy, subject.config.train)  # the training loop's own (fused) AdamW
    generator = torch.Generator(device=subject.batch["state"].device).manual_seed(0)
    device = subject.batch["state"].device

    def step() -> None:
        with autocast(precision, device):
            out = policy(subject.batch, generator=generator)
        optimizer.zero_grad(set_to_none=True)
        out.total.backward()
        optimizer.step()

    return step


def step_flops(subject: Subject) -> int:
    """Model FLOPs of one forward + backward of the subject's batch (fp32 graph, same op count as bf16)."""
    policy = subject.policy
    policy.train()

    def fwd_bwd() -> None:
        out = policy(subject.batch, generator=torch.Generator(device=subject.batch["state"].device))
        out.total.backward()

    flops = count_flops(fwd_bwd)
    policy.zero_grad(set_to_none=True)
    return flops


def bench_subject(
    subject: Subject, cfg: TrainBenchConfig, warmup: int | None = None, flops: bool = True
) -> dict[str, Any]:
    """Both precisions of one method: step seconds, samples/s, peak memory; plus its FLOPs per step.

    The precisions are timed interleaved (one fp32 step, one bf16 step, ...) so that a load change on a
    shared machine hits both alike; peak memory is probed afterwards, one step per precision.
    """
    result: dict[str, Any] = {"flops_per_step": step_flops(subject) if flops else None}
    steps = {precision: make_step(subject, precision) for precision in PRECISIONS}
    times = interleaved_times(steps, cfg.iters, cfg.warmup if warmup is None else warmup, cfg.device)
    for precision, step in steps.items():
        reset_peak_memory(cfg.device)
        step()
        result[precision] = {
            "step_s": times[precision],
            "samples_per_s": cfg.batch_size / times[precision],
            "peak_memory": peak_memory(cfg.device),
        }
    del steps
    gc.collect()
    result["bf16_speedup"] = ratio(result["fp32"]["step_s"], result["bf16"]["step_s"])
    return result


def paired_step_ratios(
    subject: Subject, baseline: dict[str, Any], cfg: TrainBenchConfig
) -> dict[str, float | None]:
    """Each precision's step time over the baseline's, both timed in the same rounds.

    Args:
        subject: The method.
        baseline: The baseline's step closures by precision (:func:`make_step`).
        cfg: Rounds and device.

    Returns:
        ``{precision: method step / baseline step}``.
    """
    steps = {precision: make_step(subject, precision) for precision in PRECISIONS}
    paired = {f"{BASELINE}/{precision}": fn for precision, fn in baseline.items()}
    times = interleaved_times({**steps, **paired}, cfg.iters, cfg.warmup, cfg.device)
    return {p: ratio(times[p], times[f"{BASELINE}/{p}"]) for p in PRECISIONS}


def subject_for(name: str, cfg: TrainBenchConfig, work_dir: Path, **data_fields: Any) -> Subject:
    """Build method ``name`` at the bench's size on its synthetic dataset."""
    backbone = {"size": cfg.size, "tune_llm": True}
    data = QUICK_DATA if cfg.quick else FULL_DATA
    raw = experiment(work_dir, method_section(name, cfg.size), backbone, data, cfg.batch_size, **data_fields)
    return build_subject(raw, cfg.batch_size, cfg.device)


def run_train_bench(cfg: TrainBenchConfig, work_dir: Path) -> dict[str, Any]:
    """Bench every method of ``cfg``; returns the JSON payload (``methods``, ``matmul_peak``, ratios)."""
    names = baseline_first(cfg.methods)
    torch.manual_seed(0)
    peak = {"bf16_flops_per_s": matmul_peak(cfg.device, cfg.matmul_n, iters=max(3, cfg.iters))}
    methods: dict[str, Any] = {}
    for i, name in enumerate(names):
        subject = subject_for(name, cfg, work_dir, num_workers=0)
        # The process's first bf16 steps pay one-time kernel set-up: the first method warms up longer.
        methods[name] = bench_subject(subject, cfg, warmup=cfg.warmup * 3 if i == 0 else None)
        del subject
        gc.collect()
    # The peak is probed again after the models so that a machine slowed meanwhile shows in the spread.
    peak["bf16_flops_per_s_after"] = matmul_peak(cfg.device, cfg.matmul_n, iters=max(3, cfg.iters))
    best_peak = max(peak["bf16_flops_per_s"], peak["bf16_flops_per_s_after"])
    for result in methods.values():
        for precision in PRECISIONS:
            result[precision]["step_over_no_demo"] = None
        result["bf16_flops_per_s"] = result["flops_per_step"] / result["bf16"]["step_s"]
        result["mfu"] = result["bf16_flops_per_s"] / best_peak
    if BASELINE in methods:
        # Ratios to the baseline come from a second pass in which each method's steps and the baseline's
        # share the same rounds (the separate passes above drift with the machine's load).
        base = subject_for(BASELINE, cfg, work_dir, num_workers=0)
        baseline_steps = {precision: make_step(base, precision) for precision in PRECISIONS}
        for precision in PRECISIONS:
            methods[BASELINE][precision]["step_over_no_demo"] = 1.0
        for name in names:
            if name == BASELINE:
                continue
            subject = subject_for(name, cfg, work_dir, num_workers=0)
            for precision, value in paired_step_ratios(subject, baseline_steps, cfg).items():
                methods[name][precision]["step_over_no_demo"] = value
            del subject
            gc.collect()
    return {
        "bench": "train",
        "config": {**cfg.__dict__, "methods": names},
        "matmul_peak": peak,
        "methods": methods,
        "targets": TARGETS,
    }


def print_train(payload: dict[str, Any]) -> None:
    """The train bench's table."""
    from framework.perf.report import print_table

    rows = []
    for name, r in payload["methods"].items():
        rows.append(
            [
                name,
                r["fp32"]["samples_per_s"],
                r["bf16"]["samples_per_s"],
                r["bf16_speedup"],
                r["bf16"]["step_over_no_demo"],
                r["bf16"]["peak_memory"].get("cuda_max_allocated_mib", r["bf16"]["peak_memory"]["rss_mib"]),
                r["flops_per_step"] / 1e9,
                r["mfu"],
            ]
        )
    peak = payload["matmul_peak"]["bf16_flops_per_s"] / 1e9
    cfg = payload["config"]
    print_table(
        f"bench train: size {cfg['size']}, batch {cfg['batch_size']}, {cfg['device']}, "
        f"bf16 matmul peak {peak:.3g} GFLOP/s",
        [
            "method",
            "fp32 samp/s",
            "bf16 samp/s",
            "bf16/fp32",
            "step / no_demo (bf16)",
            "peak MiB (bf16)",
            "GFLOP/step",
            "MFU",
        ],
        rows,
    )
