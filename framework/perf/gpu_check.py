"""The one-H100 check (``scripts/gpu_check.sh``): SeeTraceAct at the official size, bf16.

At the ``n1.5`` backbone (GR00T N1.5-3B dimensions, random weights: nothing is downloaded) with
SeeTraceAct's V-JEPA 2 ViT-L demo encoder (``encoder_size: vitl``, random weights):

1. inference latency of one action chunk with the demo cached (prepared once by
   :meth:`framework.inference.BatchedPolicy.start`), end to end and split with CUDA events into the
   method's hook inputs (Perceiver Resampler over the cached features), the VLM pass
   (``backbone.encode``) and the action expert (``backbone.sample_actions``, K passes; per pass = /K),
   in two bf16 modes: bf16 autocast over fp32 weights, and bf16 weights;
2. training samples/s and peak memory at batch 32 (bf16 autocast, AdamW, cached demo features), halving
   the batch on an out-of-memory error.

The anchor is GR00T N1.5's own figure on one H100: 47.88 ms per chunk = VLM 23.18 ms + 4 x 6.18 ms.
``--dry-run`` runs the same code on CPU at tiny sizes.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from framework.perf.measure import median_time, peak_memory, ratio, reset_peak_memory, synchronize
from framework.perf.report import write_json
from framework.perf.setup import QUICK_DATA, Subject, build_subject, demo_input, experiment, method_section

ANCHOR = {"chunk_ms": 47.88, "vlm_ms": 23.18, "action_expert_pass_ms": 6.18, "passes": 4}


class PartTimer:
    """Wall time of named calls: CUDA events on a GPU, ``perf_counter`` after a sync on CPU.

    Args:
        device: Where the timed work runs.
    """

    def __init__(self, device: torch.device) -> None:
        self.device = device
        self.pending: dict[str, list[tuple[Any, Any]]] = {}

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` recording the span of every call under ``name``."""

        def timed(*args: Any, **kwargs: Any) -> Any:
            start, end = self._mark(), None
            out = fn(*args, **kwargs)
            end = self._mark()
            self.pending.setdefault(name, []).append((start, end))
            return out

        return timed

    def _mark(self) -> Any:
        if self.device.type == "cuda":
            event = torch.cuda.Event(enable_timing=True)
            event.record()
            return event
        return time.perf_counter()

    def medians_ms(self) -> dict[str, float]:
        """Median milliseconds per name since the last :meth:`clear`."""
        synchronize(self.device)
        out = {}
        for name, spans in self.pending.items():
            if self.device.type == "cuda":
                values = [start.elapsed_time(end) for start, end in spans]
            else:
                values = [1e3 * (end - start) for start, end in spans]
            out[name] = statistics.median(values)
        return out

    def clear(self) -> None:
        """Forget the recorded spans (e.g. the warm-up's)."""
        self.pending.clear()


def _raw(work: Path, dry: bool, batch_size: int) -> dict[str, Any]:
    size = "tiny" if dry else "n1.5"
    method = method_section("seetraceact", size) if dry else {"type": "seetraceact", "encoder_size": "vitl"}
    return experiment(work, method, {"size": size}, QUICK_DATA, batch_size, num_workers=0)


def chunk_latency(subject: Subject, device: torch.device, mode: str, warmup: int, iters: int) -> dict:
    """Latency of one cached-demo chunk in ``mode`` (``autocast`` or ``bf16_weights``), split in parts."""
    from framework.inference import BatchedPolicy

    policy = subject.policy
    if mode == "bf16_weights":
        from framework.inference.precision import to_inference_dtype

        policy = to_inference_dtype(policy.eval(), torch.bfloat16)
    cfg = subject.config.data
    runner = BatchedPolicy(
        policy, subject.data.normalizer, cfg.state_key, cfg.action_key, cfg.embodiment_id, device
    )
    frames, length = demo_input(subject)
    session = runner.start(subject.batch["instruction"][0], frames, episode_length=length)
    images = subject.batch["images"][:1].cpu()
    states = np.zeros((1, subject.data.state_dim), dtype=np.float32)
    timer = PartTimer(device)
    backbone, method = policy.backbone, policy.method
    originals = {"encode": backbone.encode, "sample_actions": backbone.sample_actions}
    backbone.encode = timer.wrap("vlm", backbone.encode)
    backbone.sample_actions = timer.wrap("action_expert", backbone.sample_actions)
    method.hook_inputs = timer.wrap("method_hooks", method.hook_inputs)
    context = torch.autocast(device.type, dtype=torch.bfloat16) if mode == "autocast" else _null()

    def chunk() -> None:
        session.step = 0
        with context:
            runner.predict([session], images, states)

    try:
        for _ in range(warmup):
            chunk()
        timer.clear()
        total = median_time(chunk, iters, 0, device)
        parts = timer.medians_ms()
    finally:
        for name, fn in originals.items():
            setattr(backbone, name, fn)
        del method.hook_inputs
    passes = backbone.config.num_inference_steps
    return {
        "chunk_ms": 1e3 * total,
        "method_hooks_ms": parts.get("method_hooks"),
        "vlm_ms": parts.get("vlm"),
        "action_expert_ms": parts.get("action_expert"),
        "action_expert_pass_ms": parts["action_expert"] / passes if "action_expert" in parts else None,
        "passes": passes,
        "chunk_over_anchor": ratio(1e3 * total, ANCHOR["chunk_ms"]),
    }


class _null:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


def training(work: Path, dry: bool, device: torch.device, batch_size: int, warmup: int, iters: int) -> dict:
    """Training samples/s and peak memory at ``batch_size`` (halved on out-of-memory until it fits)."""
    from framework.perf.train import make_step

    errors = []
    while batch_size >= 1:
        subject = None
        try:
            subject = build_subject(_raw(work, dry, batch_size), batch_size, device)
            step = make_step(subject, "bf16")
            step()
            reset_peak_memory(device)
            seconds = median_time(step, iters, warmup, device)
            return {
                "batch_size": batch_size,
                "step_s": seconds,
                "samples_per_s": batch_size / seconds,
                "peak_memory": peak_memory(device),
                "trainable_params": sum(p.numel() for p in subject.policy.parameters() if p.requires_grad),
                "params": sum(p.numel() for p in subject.policy.parameters()),
                "errors": errors,
            }
        except torch.cuda.OutOfMemoryError as exc:
            errors.append(f"batch {batch_size}: out of memory ({str(exc).splitlines()[0]})")
            batch_size //= 2
        finally:
            del subject
            gc.collect()
            if device.type == "cuda":
                torch.cuda.empty_cache()
    return {"errors": errors}


def run(dry: bool, batch_size: int, warmup: int, iters: int, work: Path) -> dict[str, Any]:
    """Both parts of the check; returns the JSON payload."""
    device = torch.device("cpu" if dry else "cuda")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("gpu_check: no CUDA device (use --dry-run on CPU)")
    torch.backends.cuda.matmul.allow_tf32 = True
    inference: dict[str, Any] = {}
    subject = build_subject(_raw(work, dry, 1), 1, device)
    for mode in ("autocast", "bf16_weights"):
        try:
            inference[mode] = chunk_latency(subject, device, mode, warmup, iters)
        except Exception as exc:  # a dtype path that does not work is a finding, not a crash
            inference[mode] = {"error": f"{type(exc).__name__}: {exc}"}
    del subject
    gc.collect()
    if device.type == "cuda":
        torch.cuda.empty_cache()
    train = training(work, dry, device, batch_size, warmup, iters)
    return {
        "check": "gpu_check",
        "dry_run": dry,
        "backbone_size": "tiny" if dry else "n1.5",
        "demo_encoder": "tiny" if dry else "vitl",
        "anchor_gr00t_n15_h100": ANCHOR,
        "inference": inference,
        "training": train,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m framework.perf.gpu_check [--dry-run] [--out FILE.json] [--batch-size N]``."""
    p = argparse.ArgumentParser(prog="gpu_check", description=__doc__.splitlines()[0])
    p.add_argument("--dry-run", action="store_true", help="same code on CPU at tiny sizes")
    p.add_argument(
        "--out", default="outputs/gpu_check.json", help="JSON file (default: outputs/gpu_check.json)"
    )
    p.add_argument("--batch-size", type=int, help="training batch (default: 32; dry run: 2)")
    p.add_argument("--warmup", type=int, help="untimed calls (default: 5; dry run: 1)")
    p.add_argument("--iters", type=int, help="timed calls (default: 20; dry run: 2)")
    p.add_argument("--work-dir", help="datasets and demo-feature cache (default: a temporary directory)")
    args = p.parse_args(argv)
    dry = args.dry_run
    batch = args.batch_size or (2 if dry else 32)
    warmup = args.warmup if args.warmup is not None else (1 if dry else 5)
    iters = args.iters or (2 if dry else 20)
    with tempfile.TemporaryDirectory(prefix="dcvla_gpu_check_") as tmp:
        payload = run(dry, batch, warmup, iters, Path(args.work_dir or tmp))
    write_json(args.out, payload)
    _print(payload)
    print(f"wrote {args.out}")
    return 0


def _print(payload: dict[str, Any]) -> None:
    from framework.perf.report import print_table

    rows = []
    for mode, r in payload["inference"].items():
        if "error" in r:
            rows.append([mode, r["error"][:60], None, None, None, None])
            continue
        rows.append(
            [
                mode,
                r["chunk_ms"],
                r["method_hooks_ms"],
                r["vlm_ms"],
                r["action_expert_pass_ms"],
                r["chunk_over_anchor"],
            ]
        )
    rows.append(
        [
            "GR00T N1.5 (H100)",
            ANCHOR["chunk_ms"],
            None,
            ANCHOR["vlm_ms"],
            ANCHOR["action_expert_pass_ms"],
            1.0,
        ]
    )
    print_table(
        f"one chunk, demo cached, backbone {payload['backbone_size']}",
        ["mode", "chunk ms", "hooks ms", "VLM ms", "expert ms/pass", "/ anchor"],
        rows,
    )
    t = payload["training"]
    if "samples_per_s" in t:
        mem = t["peak_memory"]
        print_table(
            "training (bf16 autocast, AdamW)",
            ["batch", "samples/s", "peak MiB"],
            [[t["batch_size"], t["samples_per_s"], mem.get("cuda_max_allocated_mib", mem["rss_mib"])]],
        )
    for error in t.get("errors", []):
        print(f"training: {error}")


if __name__ == "__main__":
    sys.exit(main())
