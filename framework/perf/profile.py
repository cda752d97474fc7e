"""``dcvla bench profile``: where one training step's time goes, per op, fp32 beside bf16.

``torch.profiler`` over a few training steps of one method (built as ``bench train`` builds it), for both
precisions, self CPU (or CUDA) time per step grouped by op (optionally by op and input shape), sorted by
the larger of the two. This is the table behind the changes recorded in ``docs/performance.md``; the
profiler's per-op overhead inflates the many small ops, so read it for shares, and time with ``bench
train``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from framework.perf.train import PRECISIONS, TrainBenchConfig, make_step, subject_for


@dataclass(frozen=True)
class ProfileConfig:
    """One ``bench profile`` run.

    Attributes:
        method: The method to profile.
        size: Backbone size preset (None: ``bench train``'s, ``tiny`` with ``quick``).
        batch_size: Samples per step (None: ``bench train``'s).
        warmup: Unprofiled steps per precision first.
        steps: Profiled steps per precision (the table is per step).
        by_shape: Group by op and input shapes instead of by op.
        rows: Rows of the table.
        device: ``cpu`` or ``cuda``.
        quick: Tiny dataset and backbone.
    """

    method: str = "no_demo"
    size: str | None = None
    batch_size: int | None = None
    warmup: int = 3
    steps: int = 3
    by_shape: bool = False
    rows: int = 25
    device: str = "cpu"
    quick: bool = False


def _self_times(prof: Any, steps: int, device: str, by_shape: bool) -> dict[str, dict[str, float]]:
    """``{op key: {"ms": self time per step, "calls": calls per step}}``."""
    out = {}
    attr = "self_device_time_total" if device == "cuda" else "self_cpu_time_total"
    for event in prof.key_averages(group_by_input_shape=by_shape):
        key = event.key if not by_shape else f"{event.key} {event.input_shapes}"
        out[key] = {"ms": getattr(event, attr) / steps / 1e3, "calls": event.count / steps}
    return out


def run_profile(cfg: ProfileConfig, work_dir: Path) -> dict[str, Any]:
    """Profile ``cfg.method``'s training step in both precisions; returns the JSON payload."""
    from torch.profiler import ProfilerActivity, profile

    sizes = {"size": cfg.size, "batch_size": cfg.batch_size, "device": cfg.device}
    train_cfg = TrainBenchConfig.from_sizes(cfg.quick, methods=(cfg.method,), **sizes)
    resolved = {**cfg.__dict__, "size": train_cfg.size, "batch_size": train_cfg.batch_size}
    subject = subject_for(cfg.method, train_cfg, work_dir, num_workers=0)
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cfg.device == "cuda" else [])
    per_precision = {}
    for precision in PRECISIONS:
        step = make_step(subject, precision)
        for _ in range(cfg.warmup):
            step()
        with profile(activities=activities, record_shapes=cfg.by_shape) as prof:
            for _ in range(cfg.steps):
                step()
            if cfg.device == "cuda":
                torch.cuda.synchronize()
        per_precision[precision] = _self_times(prof, cfg.steps, cfg.device, cfg.by_shape)
    keys = set().union(*(set(times) for times in per_precision.values()))

    def larger(key: str) -> float:
        return max(per_precision[p].get(key, {"ms": 0.0})["ms"] for p in PRECISIONS)

    ops = []
    for key in sorted(keys, key=larger, reverse=True)[: cfg.rows]:
        ops.append({"op": key, **{p: per_precision[p].get(key, {"ms": 0.0, "calls": 0}) for p in PRECISIONS}})
    totals = {p: sum(v["ms"] for v in per_precision[p].values()) for p in PRECISIONS}
    return {"bench": "profile", "config": resolved, "total_self_ms": totals, "ops": ops}


def print_profile(payload: dict[str, Any]) -> None:
    """The profile table: op, then self ms and calls per step in each precision."""
    from framework.perf.report import print_table

    cfg, totals = payload["config"], payload["total_self_ms"]
    rows = [
        [r["op"][:110], *(x for p in PRECISIONS for x in (r[p]["ms"], r[p]["calls"]))] for r in payload["ops"]
    ]
    print_table(
        f"bench profile: {cfg['method']}, size {cfg['size']}, batch {cfg['batch_size']}, {cfg['device']}: "
        f"self ms per step (total fp32 {totals['fp32']:.1f}, bf16 {totals['bf16']:.1f})",
        ["op", "fp32 ms", "fp32 calls", "bf16 ms", "bf16 calls"],
        rows,
    )
