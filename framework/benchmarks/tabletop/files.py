"""The on-disk layout of a generated tabletop benchmark, stated once (generation, training, evaluation).

A benchmark directory holds (:mod:`framework.benchmarks.tabletop.generate` writes it)::

    robot/               Panda training episodes (the policy's dataset)
    demos_gr1/           the GR1 demonstration paired with each robot episode (cross-embodiment demos)
    demos_panda/         the same-embodiment demos of the robot episodes
    eval/seeds.json      the evaluation seeds per task, their initial states, demo indices and split
    eval/demos_gr1/      the GR1 demo of each evaluation seed
    eval/demos_panda/    the Panda demo of each evaluation seed
    benchmark.json       the generation settings, the datasets and the experts' success counts

Import-free (no numpy, no simulator): the experiment schema reads it.
"""

from __future__ import annotations

from framework.core.benchmark import MANIFEST

ROBOT_SET = "robot"  # Panda training episodes
DEMO_SET = "demos_gr1"  # their paired GR1 demonstrations
DEMO_PANDA_SET = "demos_panda"  # same-embodiment demos: each robot episode seen by its task's demo camera
EVAL_DIR = "eval"  # evaluation seeds and their demos
EVAL_GR1_SET = f"{EVAL_DIR}/demos_gr1"  # cross-embodiment demos of the evaluation seeds
EVAL_PANDA_SET = f"{EVAL_DIR}/demos_panda"  # same-embodiment demos of the evaluation seeds
SEEDS_FILE = f"{EVAL_DIR}/seeds.json"  # evaluation seeds, initial states and demo episode indices
TRAINING_DEMOS = {"cross": DEMO_SET, "same": DEMO_PANDA_SET}  # demo kind -> training demo set
EVAL_DEMOS = {"cross": (EVAL_GR1_SET, "gr1"), "same": (EVAL_PANDA_SET, "panda")}  # -> (set, seeds.json key)
ENV_CAMERAS = ("front", "side", "wrist")  # the cameras the env renders (observation.images.<name>)

__all__ = [
    "DEMO_PANDA_SET",
    "DEMO_SET",
    "ENV_CAMERAS",
    "EVAL_DEMOS",
    "EVAL_DIR",
    "EVAL_GR1_SET",
    "EVAL_PANDA_SET",
    "MANIFEST",
    "ROBOT_SET",
    "SEEDS_FILE",
    "TRAINING_DEMOS",
]
