"""Side-by-side cost of a camera image under the offscreen rendering settings, for the Panda and the GR1.

``python -m framework.benchmarks.tabletop.bench_render [--task pick_coke] [--size 128] [--rounds 5]``
builds one env per setting and alternates batches of renders between them, so that all see the same machine
load, then prints the median per-image times and their ratios to MuJoCo's defaults:

* ``default``: 4x multisampling, mirror reflections, the robots' full visual meshes;
* ``fast``: ``scene.FAST_RENDERING`` (no multisampling, no reflections);
* ``fast+meshes``: also ``scene.SIMPLE_RENDER_MESHES`` (decimated visual meshes, ``render_meshes.py``).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np

SETTINGS = {"default": (False, False), "fast": (True, False), "fast+meshes": (True, True)}


def _env(task: str, robot: str, size: int, fast: bool, meshes: bool):
    from framework.benchmarks.tabletop import scene
    from framework.benchmarks.tabletop.env import TabletopEnv

    previous = scene.FAST_RENDERING, scene.SIMPLE_RENDER_MESHES
    scene.FAST_RENDERING, scene.SIMPLE_RENDER_MESHES = fast, meshes
    try:
        env = TabletopEnv(task, robot=robot, cameras=("front",), image_size=size)
        env.reset(seed=0)
    finally:
        scene.FAST_RENDERING, scene.SIMPLE_RENDER_MESHES = previous
    return env


def _time(env, renders: int) -> float:
    start = time.perf_counter()
    for _ in range(renders):
        env._render("front")
    return (time.perf_counter() - start) / renders


def main(argv: Sequence[str] | None = None) -> int:
    """Print the per-image render times of each setting and their speedups over ``default``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pick_coke")
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--rounds", type=int, default=5, help="alternating batches of 10 renders each")
    args = parser.parse_args(argv)
    print(
        f"{'robot':6s} " + " ".join(f"{name + ' ms':>15s}" for name in SETTINGS) + "   speedups over default"
    )
    for robot in ("panda", "gr1"):
        envs = {name: _env(args.task, robot, args.size, *flags) for name, flags in SETTINGS.items()}
        times: dict[str, list[float]] = {name: [] for name in SETTINGS}
        for env in envs.values():
            _time(env, 2)  # warm-up
        for _ in range(args.rounds):
            for name, env in envs.items():
                times[name].append(_time(env, 10))
        medians = {name: float(np.median(t)) for name, t in times.items()}
        ratios = ", ".join(
            f"{name} {medians['default'] / m:.2f}x" for name, m in medians.items() if name != "default"
        )
        print(f"{robot:6s} " + " ".join(f"{1000 * m:15.1f}" for m in medians.values()) + f"   {ratios}")
        for env in envs.values():
            env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
