"""``dcvla bench infer``: latency of one action chunk per method, demo prepared once vs every call.

One chunk is what a rollout asks for at each replanning step:
:meth:`framework.inference.BatchedPolicy.predict` for one session (the VLM once, then K action-expert
passes). "cached" prepares the demo once through :meth:`~framework.inference.BatchedPolicy.start` (as
rollouts do); "recomputed" calls ``start`` (so :meth:`~framework.core.method.Method.prepare_demo`, e.g. the
frozen video encoder) before every chunk. The two are timed interleaved, with ``no_demo``'s cached chunk
in the same rounds; the headline ratio is SeeTraceAct's cached chunk over that paired ``no_demo`` chunk.
"""

from __future__ import annotations

import gc
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from framework.perf.measure import interleaved_times, ratio
from framework.perf.setup import (
    BASELINE,
    FULL_DATA,
    QUICK_DATA,
    FromSizes,
    Subject,
    baseline_first,
    build_subject,
    demo_input,
    experiment,
    method_section,
)

TARGETS = {"cached_over_no_demo_seetraceact": 1.15}


@dataclass(frozen=True)
class InferBenchConfig(FromSizes):
    """Sizes of one ``bench infer`` run.

    Attributes:
        methods: Methods to bench (None: every registered method).
        size: Backbone size preset.
        num_steps: Action-expert Euler steps K per chunk.
        warmup: Untimed rounds.
        iters: Timed rounds (median reported).
        device: ``cpu`` or ``cuda``.
        quick: Tiny dataset instead of the mp4 one.
    """

    methods: tuple[str, ...] | None = None
    size: str = "small"
    num_steps: int = 4
    warmup: int = 3
    iters: int = 10
    device: str = "cpu"
    quick: bool = False

    # --quick: tiny backbone, 2 warm-up + 5 timed rounds
    QUICK_SIZES: ClassVar[dict[str, Any]] = {"size": "tiny", "warmup": 2, "iters": 5}


def chunk_callables(subject: Subject, device: str) -> dict[str, Any]:
    """``{"cached": fn, "recomputed": fn}``: one chunk with the demo prepared once / before every chunk."""
    from framework.inference import BatchedPolicy

    data = subject.data
    cfg = subject.config.data
    runner = BatchedPolicy(
        subject.policy, data.normalizer, cfg.state_key, cfg.action_key, cfg.embodiment_id, device
    )
    instruction = subject.batch["instruction"][0]
    frames, length = demo_input(subject)
    images = subject.batch["images"][:1].cpu()
    states = np.zeros((1, data.state_dim), dtype=np.float32)
    session = runner.start(instruction, frames, episode_length=length)

    def cached() -> None:
        session.step = 0
        runner.predict([session], images, states)

    def recomputed() -> None:
        fresh = runner.start(instruction, frames, episode_length=length)
        runner.predict([fresh], images, states)

    return {"cached": cached, "recomputed": recomputed}


def run_infer_bench(cfg: InferBenchConfig, work_dir: Path) -> dict[str, Any]:
    """Bench every method of ``cfg``; returns the JSON payload."""
    names = baseline_first(cfg.methods)
    data = QUICK_DATA if cfg.quick else FULL_DATA
    backbone = {"size": cfg.size, "tune_llm": True, "num_inference_steps": cfg.num_steps}
    methods: dict[str, Any] = {}
    baseline_chunk: Any = None
    for i, name in enumerate(names):
        raw = experiment(work_dir, method_section(name, cfg.size), backbone, data, 1, num_workers=0)
        subject = build_subject(raw, 1, cfg.device)
        warmup = cfg.warmup * 3 if i == 0 else cfg.warmup  # the process's first calls pay one-time set-up
        fns = chunk_callables(subject, cfg.device)
        paired = {} if baseline_chunk is None else {BASELINE: baseline_chunk}
        times = interleaved_times({**fns, **paired}, cfg.iters, warmup, cfg.device)
        methods[name] = {
            "cached_ms": 1e3 * times["cached"],
            "recomputed_ms": 1e3 * times["recomputed"],
            "recomputed_over_cached": ratio(times["recomputed"], times["cached"]),
            # Paired: the baseline's cached chunk re-timed in the same rounds (the baseline itself: 1).
            "cached_over_no_demo": 1.0 if name == BASELINE else ratio(times["cached"], times.get(BASELINE)),
        }
        if name == BASELINE:  # kept: re-timed beside every other method
            baseline_chunk = fns["cached"]
        else:
            del subject, fns
        gc.collect()
    return {
        "bench": "infer",
        "config": {**cfg.__dict__, "methods": names},
        "methods": methods,
        "targets": TARGETS,
    }


def print_infer(payload: dict[str, Any]) -> None:
    """The infer bench's table."""
    from framework.perf.report import print_table

    cfg = payload["config"]
    rows = [
        [name, r["cached_ms"], r["recomputed_ms"], r["recomputed_over_cached"], r["cached_over_no_demo"]]
        for name, r in payload["methods"].items()
    ]
    print_table(
        f"bench infer: one chunk (VLM + {cfg['num_steps']} expert steps), size {cfg['size']}, "
        f"{cfg['device']}",
        ["method", "cached ms", "recomputed ms", "recomp/cached", "cached / no_demo"],
        rows,
    )
