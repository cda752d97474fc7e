"""Side-by-side cost of a camera image with the default and the fast offscreen rendering settings.

``python -m framework.benchmarks.tabletop.bench_render [--task pick_coke] [--size 128] [--rounds 5]``
builds one env with MuJoCo's defaults (4x multisampling, mirror reflections) and one with
``scene.FAST_RENDERING`` (neither), then alternates batches of renders between them so that both see the
same machine load, and prints the per-image times and their ratio, for the Panda and the GR1.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np


def _env(task: str, robot: str, size: int, fast: bool):
    from framework.benchmarks.tabletop import scene
    from framework.benchmarks.tabletop.env import TabletopEnv

    previous, scene.FAST_RENDERING = scene.FAST_RENDERING, fast
    try:
        env = TabletopEnv(task, robot=robot, cameras=("front",), image_size=size)
        env.reset(seed=0)
    finally:
        scene.FAST_RENDERING = previous
    return env


def _time(env, renders: int) -> float:
    start = time.perf_counter()
    for _ in range(renders):
        env._render("front")
    return (time.perf_counter() - start) / renders


def main(argv: Sequence[str] | None = None) -> int:
    """Print default vs fast per-image render times and the speedup."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pick_coke")
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--rounds", type=int, default=5, help="alternating batches of 10 renders each")
    args = parser.parse_args(argv)
    print(f"{'robot':6s} {'default ms':>11s} {'fast ms':>8s} {'speedup':>8s}")
    for robot in ("panda", "gr1"):
        envs = {fast: _env(args.task, robot, args.size, fast) for fast in (False, True)}
        times: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(args.rounds):
            for fast, env in envs.items():
                times[fast].append(_time(env, 10))
        slow, quick = float(np.median(times[False])), float(np.median(times[True]))
        print(f"{robot:6s} {1000 * slow:11.1f} {1000 * quick:8.1f} {slow / quick:7.2f}x")
        for env in envs.values():
            env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
