"""``dcvla bench data``: loader throughput vs the training step's consumption; demo-cache hit vs miss.

The loader is the run's own (:meth:`framework.training.data.TrainingData.dataloader`, default
``data.num_workers``) over the same samples the train bench's step consumes; the step rate is measured in
the same run (:mod:`framework.perf.train`). A miss of the demo-feature cache
(:class:`framework.data.demo_cache.DemoFeatureCache`) encodes the demo with the method's frozen encoder and
writes the file; a hit reads it back; both go through a fresh cache object, as
:meth:`framework.inference.BatchedPolicy.start` does.
"""

from __future__ import annotations

import gc
import itertools
import time
from pathlib import Path
from typing import Any

import torch

from framework.perf.measure import interleaved_times, ratio
from framework.perf.setup import Subject, demo_input
from framework.perf.train import TrainBenchConfig, bench_subject, subject_for

DEFAULT_METHODS = ("no_demo", "seetraceact")
TARGETS = {"loader_over_step": 2.0}


def loader_rate(subject: Subject, batch_size: int, batches: int) -> tuple[float, int]:
    """Samples/s of the run's DataLoader after its workers started (the first batches are not timed).

    Returns:
        ``(samples per second, worker processes)``.
    """
    from framework.training.sampler import ResumableSampler

    data = subject.data
    workers = data.config.data.num_workers
    loader = data.dataloader(batch_size, ResumableSampler(len(data.samples), seed=0), seed=0)
    batches_iter = iter(loader)
    for _ in itertools.islice(batches_iter, max(1, workers)):  # worker start-up and first prefetch
        pass
    start = time.perf_counter()
    for _ in itertools.islice(batches_iter, batches):
        pass
    seconds = time.perf_counter() - start
    del batches_iter, loader
    return batches * batch_size / seconds, workers


def cache_times(subject: Subject, work_dir: Path, iters: int) -> dict[str, Any] | None:
    """Median hit and miss seconds of the demo-feature cache for the subject's first demo (None: no cache)."""
    from framework.data.demo_cache import DemoFeatureCache, demo_feature_key

    method = subject.policy.method
    encoder = method.cacheable_demo_encoder()
    request = method.data_requirements().demo
    frames, _ = demo_input(subject)
    if encoder is None or request is None or frames is None:
        return None
    device = next(encoder.parameters()).device
    batch = frames.unsqueeze(0).to(device)
    root = Path(subject.config.data.demo_dataset)
    camera = request.camera or "demo"
    key = demo_feature_key(encoder.cache_key(), camera, request.image_size)
    counter = itertools.count()

    def compute() -> torch.Tensor:
        with torch.no_grad():
            return encoder(batch)[0].cpu()

    def miss() -> None:
        DemoFeatureCache(work_dir / "miss" / str(next(counter))).load_or_compute(root, 0, key, compute)

    hit_root = work_dir / "hit"
    DemoFeatureCache(hit_root).load_or_compute(root, 0, key, compute)

    def hit() -> None:
        assert DemoFeatureCache(hit_root).load(root, 0, key) is not None

    times = interleaved_times({"miss": miss, "hit": hit}, iters, 1, device)
    return {
        "miss_ms": 1e3 * times["miss"],
        "hit_ms": 1e3 * times["hit"],
        "miss_over_hit": ratio(times["miss"], times["hit"]),
    }


def run_data_bench(cfg: TrainBenchConfig, work_dir: Path, batches: int = 8) -> dict[str, Any]:
    """Loader vs step rate per method of ``cfg.methods`` (default: no_demo, seetraceact) and the cache times.

    Args:
        cfg: Sizes (as ``bench train``'s, whose step rate is the consumption rate).
        work_dir: Datasets and caches.
        batches: Timed loader batches.
    """
    names = list(cfg.methods or DEFAULT_METHODS)
    methods: dict[str, Any] = {}
    for i, name in enumerate(names):
        subject = subject_for(name, cfg, work_dir)  # the config's default data.num_workers
        step = bench_subject(subject, cfg, warmup=cfg.warmup * 3 if i == 0 else None, flops=False)
        consumption = max(step["fp32"]["samples_per_s"], step["bf16"]["samples_per_s"])
        rate, workers = loader_rate(subject, cfg.batch_size, batches)
        methods[name] = {
            "num_workers": workers,
            "loader_samples_per_s": rate,
            "step_samples_per_s": {p: step[p]["samples_per_s"] for p in ("fp32", "bf16")},
            "loader_over_step": ratio(rate, consumption),
            "demo_cache": cache_times(subject, work_dir / f"cache_{name}", max(3, cfg.iters)),
        }
        del subject
        gc.collect()
    return {
        "bench": "data",
        "config": {**cfg.__dict__, "methods": names, "loader_batches": batches},
        "methods": methods,
        "targets": TARGETS,
    }


def print_data(payload: dict[str, Any]) -> None:
    """The data bench's table."""
    from framework.perf.report import print_table

    rows = []
    for name, r in payload["methods"].items():
        cache = r["demo_cache"] or {}
        step = max(r["step_samples_per_s"].values())
        rows.append(
            [
                name,
                r["num_workers"],
                r["loader_samples_per_s"],
                step,
                r["loader_over_step"],
                cache.get("miss_ms"),
                cache.get("hit_ms"),
            ]
        )
    cfg = payload["config"]
    print_table(
        f"bench data: size {cfg['size']}, batch {cfg['batch_size']}, {cfg['device']}",
        ["method", "workers", "loader samp/s", "step samp/s", "loader/step", "cache miss ms", "cache hit ms"],
        rows,
    )
