"""Diagnostic: which button a trained policy presses on press_button's evaluation seeds.

Pink is the instruction's button, blue the distractor; each rollout reports how deep each went.

    python scripts/which_button.py RUN_DIR [--episodes N]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    """Roll the run's latest checkpoint out on the first press_button seeds and print the button depths."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("run_dir")
    parser.add_argument("--episodes", type=int, default=6)
    args = parser.parse_args()
    from framework.benchmarks.tabletop.env import TabletopEnv
    from framework.config.loader import load_experiment
    from framework.inference import PolicyRunner

    (run,) = load_experiment(Path(args.run_dir) / "config.yaml")
    bench = Path(run.config.data.dataset).parent
    seeds = json.loads((bench / "eval" / "seeds.json").read_text())["seeds"]
    seeds = [s for s in seeds if s["task"] == "press_button"]
    runner = PolicyRunner.from_run(Path(args.run_dir))
    cameras = tuple(c.rsplit(".", 1)[-1] for c in runner.batched.meta["cameras"])
    size = json.loads((bench / "benchmark.json").read_text())["generation"]["image_size"]
    env = TabletopEnv("press_button", robot="panda", cameras=cameras, image_size=size)
    for entry in seeds[: args.episodes]:
        state = {k: np.asarray(v) for k, v in entry["initial_state"].items()}
        obs, _ = env.reset(seed=entry["seed"], options={"object_state": state})
        runner.reset(entry["instruction"])
        deepest = {"pink_button": 0.0, "blue_button": 0.0}
        success = False
        for _ in range(0, 200, 8):
            images = np.stack([obs["images"][c] for c in cameras]).transpose(0, 3, 1, 2)
            chunk = runner.predict_chunk(images, obs["state"], executed=8)
            for action in chunk[:8]:
                obs, _, terminated, _, info = env.step(action)
                for button in deepest:
                    depth = float(env.scene.sim.data.get_joint_qpos(f"{button}_press"))
                    deepest[button] = min(deepest[button], depth)
                success = bool(info["success"])
                if terminated:
                    break
            if success:
                break
        depths = {k: round(1000 * v, 1) for k, v in deepest.items()}
        print(json.dumps({"seed": entry["seed"], "success": success, "deepest_mm": depths}))
    env.close()


if __name__ == "__main__":
    main()
