"""Target interaction ratio (TIR): how much of a static view the region the robot must act on covers.

The paper (§5.3, Fig. "Target interaction regions", Table 5) defines TIR as the area ratio of a task's
target interaction region to the full camera view; a small TIR marks a precision-sensitive task. Here the
region is the task's target geoms (``TaskSpec.target``: the button cap, the block to stack onto, the lid,
the object to pick, the target square, ...) and the area comes from MuJoCo's per-geom segmentation of
the ``front`` static camera at reset, averaged over a few seeds (objects move between seeds).

``python -m framework.benchmarks.tabletop.tir --write`` measures every task and rewrites ``tir.json``
next to this module (the benchmark metadata that ``dcvla benchmark info tabletop`` prints and the
precision-sensitive split is checked against).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from framework.core.atomic import atomic_write_text

TIR_FILE = Path(__file__).with_name("tir.json")  # the measured TIR of every task (committed metadata)
TIR_CAMERA = "front"  # the static view TIR is measured in
TIR_IMAGE_SIZE = 128  # its resolution, pixels
TIR_SEEDS = (0, 1, 2, 3, 4)  # reset seeds averaged over


def measure_tir(
    task: str, seeds: Sequence[int] = TIR_SEEDS, camera: str = TIR_CAMERA, image_size: int = TIR_IMAGE_SIZE
) -> float:
    """The mean fraction of ``camera``'s pixels that show the task's target geoms at reset.

    Args:
        task: Task name.
        seeds: Reset seeds to average over.
        camera: A static camera.
        image_size: Square image size, pixels.

    Returns:
        TIR in [0, 1].
    """
    from framework.benchmarks.tabletop.env import TabletopEnv
    from framework.benchmarks.tabletop.tasks import TASKS

    env = TabletopEnv(task, robot="panda", cameras=(camera,), image_size=image_size, segmentation=True)
    try:
        ratios = []
        for seed in seeds:
            env.reset(seed=seed)
            ids = set().union(*(env.geom_ids(prefix) for prefix in TASKS[task].target))
            if not ids:
                raise ValueError(f"task {task}: no geom matches its target {TASKS[task].target!r}")
            mask = np.isin(env.segmentation(camera), list(ids))
            ratios.append(float(mask.mean()))
    finally:
        env.close()
    return float(np.mean(ratios))


def load_tir(path: Path = TIR_FILE) -> dict[str, float]:
    """``{task: TIR}`` from the benchmark metadata (fractions, not percent)."""
    data = json.loads(Path(path).read_text())
    return {task: float(value) for task, value in data["tir"].items()}


def measure_all(tasks: Sequence[str] | None = None) -> dict[str, Any]:
    """TIR of ``tasks`` (None: all) with the measurement settings, as written to ``tir.json``."""
    from framework.benchmarks.tabletop.tasks import TASKS

    names = list(tasks) if tasks else list(TASKS)
    return {
        "camera": TIR_CAMERA,
        "image_size": TIR_IMAGE_SIZE,
        "seeds": list(TIR_SEEDS),
        "tir": {name: round(measure_tir(name), 6) for name in names},
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Measure TIR for every task; print it, and with ``--write`` update ``tir.json``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"rewrite {TIR_FILE.name}")
    parser.add_argument(
        "--tasks", nargs="*", help="only these tasks (default: all; --write keeps the others)"
    )
    args = parser.parse_args(argv)
    data = measure_all(args.tasks)
    for task, value in sorted(data["tir"].items(), key=lambda kv: kv[1]):
        print(f"{task:24s} {100 * value:6.2f} %")
    if args.write:
        if args.tasks and TIR_FILE.is_file():  # a subset updates its tasks and keeps the others
            data["tir"] = {**load_tir(), **data["tir"]}
        atomic_write_text(TIR_FILE, json.dumps(data, indent=2) + "\n")
        print(f"wrote {TIR_FILE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
