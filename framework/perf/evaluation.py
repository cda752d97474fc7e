"""``dcvla bench eval``: environment steps/s of ``dcvla eval`` with 1 and 2 env workers, side by side.

A small tabletop benchmark (one task, a few evaluation seeds) is generated into the work directory and a
policy is trained on it for two steps; the evaluation then runs alternately with 1 and 2 worker processes
(round by round, so machine load hits both), each round a fresh evaluation of every seed to a fixed step
limit. Reported per worker count: the median wall time of a round, control steps/s and episodes/min
(both include loading the policy and starting the workers, as a user's ``dcvla eval`` does), and the
2-worker speedup.
"""

from __future__ import annotations

import json
import shutil
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from framework.perf.report import fmt, machine, print_table

TASK = "press_button"  # the benchmark's task (short expert episodes, two static views)


@dataclass(frozen=True)
class EvalBenchConfig:
    """Sizes of the eval bench."""

    size: str = "small"  # backbone size of the evaluated policy
    method: str = "no_demo"  # evaluated method
    eval_seeds: int = 4  # evaluation episodes per round
    image_size: int = 64  # camera images, pixels
    max_steps: int = 96  # step limit of every episode (untrained policies run to it)
    executed_steps: int = 8  # actions executed per chunk
    rounds: int = 2  # rounds per worker count (the median is reported)
    workers: tuple[int, ...] = (1, 2)  # worker counts compared

    @classmethod
    def quick_config(cls) -> EvalBenchConfig:
        """Tiny sizes for the tests."""
        return cls(size="tiny", eval_seeds=2, image_size=32, max_steps=16, rounds=1)


def _prepare(cfg: EvalBenchConfig, work: Path) -> Path:
    """Generate the benchmark and train the policy (once per work directory); returns the run directory."""
    from framework.benchmarks.tabletop.generate import GenerationConfig, generate
    from framework.config.loader import load_experiment
    from framework.training.loop import train

    bench = work / f"tabletop_{cfg.eval_seeds}x{cfg.image_size}px"
    generation = GenerationConfig(
        tasks=(TASK,), episodes=1, eval_seeds=cfg.eval_seeds, image_size=cfg.image_size, vcodec="h264"
    )
    generate(generation, bench, progress=False)
    run_dir = work / f"run_{cfg.method}_{cfg.size}"
    experiment = {
        "name": f"bench_eval_{cfg.method}",
        "output_dir": str(work / "outputs"),
        "backbone": {"type": "gr00t_n15", "size": cfg.size, "tune_llm": True},
        "method": {"type": cfg.method},
        "data": {
            "dataset": str(bench / "robot"),
            "benchmark": {
                "type": "tabletop",
                "split": None,
                "tasks": [TASK],
                "episodes": 1,
                "eval_seeds": cfg.eval_seeds,
                "image_size": cfg.image_size,
                "vcodec": "h264",
            },
            "num_workers": 0,
            "demo_cache_dir": str(work / "demo_cache"),
        },
        "train": {"steps": 2, "batch_size": 2, "warmup_steps": 0, "checkpoint_every": 2, "device": "cpu"},
        "eval": {"device": "cpu", "max_steps": cfg.max_steps, "executed_steps": cfg.executed_steps},
    }
    path = work / "bench_eval.yaml"
    path.write_text(yaml.safe_dump(experiment, sort_keys=False))
    (run,) = load_experiment(path)
    train(run, run_dir, progress=False)
    return run_dir


def run_eval_bench(cfg: EvalBenchConfig, work: Path) -> dict[str, Any]:
    """Time evaluation rounds with each worker count, interleaved.

    Args:
        cfg: Sizes.
        work: Directory for the benchmark, the run and its evaluations.

    Returns:
        The JSON payload: per worker count ``round_s`` (median), ``steps_per_s``, ``episodes_per_min``;
        ``speedup`` of the last worker count over the first.
    """
    from framework.config.schema import EvalConfig
    from framework.evaluation import evaluate

    run_dir = _prepare(cfg, work)
    times: dict[int, list[float]] = {w: [] for w in cfg.workers}
    steps: dict[int, int] = {}
    for _ in range(cfg.rounds):
        for workers in cfg.workers:
            shutil.rmtree(run_dir / "eval", ignore_errors=True)
            start = time.perf_counter()
            summary = evaluate(run_dir, EvalConfig(workers=workers, videos_per_task=0), progress=False)
            times[workers].append(time.perf_counter() - start)
            records = (run_dir / "eval" / "episodes.jsonl").read_text().splitlines()
            steps[workers] = sum(int(json.loads(line)["steps"]) for line in records if line)
            if summary["episodes"] != cfg.eval_seeds:
                raise RuntimeError(
                    f"{run_dir}: evaluated {summary['episodes']} episodes, expected {cfg.eval_seeds}"
                )
    results = {}
    for workers, values in times.items():
        seconds = statistics.median(values)
        results[str(workers)] = {
            "round_s": seconds,
            "steps": steps[workers],
            "steps_per_s": steps[workers] / seconds,
            "episodes_per_min": 60 * cfg.eval_seeds / seconds,
        }
    first, last = str(cfg.workers[0]), str(cfg.workers[-1])
    return {
        "bench": "eval",
        "config": {**cfg.__dict__, "workers": list(cfg.workers)},
        "machine": machine(),
        "workers": results,
        "speedup": results[first]["round_s"] / results[last]["round_s"],
    }


def print_eval(payload: dict[str, Any]) -> None:
    """The eval bench's table."""
    cfg = payload["config"]
    rows = [
        [w, fmt(r["round_s"]), r["steps"], fmt(r["steps_per_s"]), fmt(r["episodes_per_min"])]
        for w, r in payload["workers"].items()
    ]
    title = (
        f"bench eval: {cfg['method']} ({cfg['size']}), {cfg['eval_seeds']} episodes x "
        f"{cfg['max_steps']} steps, {cfg['image_size']} px; speedup {fmt(payload['speedup'])}x"
    )
    print_table(title, ["workers", "round s", "steps", "steps/s", "episodes/min"], rows)
