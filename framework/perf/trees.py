"""``dcvla bench trees``: one workload timed in two source trees, alternating, as a ratio.

A speed-up is claimed against the code before it, on the same machine under the same load: this bench
checks out ``--base`` (a commit) into a temporary git worktree and runs the workload there and in the
current tree by turns (``--rounds`` each, base first), each run a fresh ``python -c`` process whose
``PYTHONPATH`` puts that tree's packages first (the venv is shared). The workload is a snippet that uses
only APIs both trees have, and prints one JSON object with ``seconds`` and ``units``. Workloads:

* ``generate``: tabletop data generation, ``make_slot`` over ``--slots`` training slots and as many
  evaluation slots of ``--task`` at ``--size`` px (rendered rollouts, retries: what
  ``dcvla data generate`` does per slot, without the encoding); units: slots.
* ``render``: ``--renders`` front-camera images of ``--task`` for the Panda and the GR1 at ``--size`` px;
  units: images.
* ``train``: ``dcvla train``'s loop (:func:`framework.training.loop.train`) for ``--steps`` steps of
  ``--method`` with the backbone, method and ``train:`` sections of the tree's own
  ``experiments/tabletop/demo_needed.yaml`` (its precision included), on a synthetic dataset at that file's
  image size and cameras instead of the generated benchmark; the first step (warm-up) is not counted;
  units: samples.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

GENERATE = """
import json, time
from framework.benchmarks.tabletop.generate import EnvPool, GenerationConfig, Slot, make_slot
cfg = GenerationConfig(
    tasks=({task!r},), episodes={slots}, eval_seeds={slots}, image_size={size}, vcodec="h264"
)
envs = EnvPool({size})
make_slot(cfg, Slot({task!r}, "train", 1000), envs)  # builds the envs (not timed)
start = time.perf_counter()
tries = 0
for split in ("train", "eval"):
    for i in range({slots}):
        result, _ = make_slot(cfg, Slot({task!r}, split, i), envs)
        tries += result.trials["panda"]
print(json.dumps({{"seconds": time.perf_counter() - start, "units": 2 * {slots}, "tries": tries}}))
"""

RENDER = """
import json, time
from framework.benchmarks.tabletop.env import TabletopEnv
envs = [TabletopEnv({task!r}, robot=r, cameras=("front",), image_size={size}) for r in ("panda", "gr1")]
for env in envs:
    env.reset(seed=0)
    env._render("front")
start = time.perf_counter()
for env in envs:
    for _ in range({renders}):
        env._render("front")
print(json.dumps({{"seconds": time.perf_counter() - start, "units": 2 * {renders}}}))
"""

TRAIN = """
import json, tempfile
from pathlib import Path
import yaml
from framework.config.loader import load_experiment
from framework.training.loop import train
raw = yaml.safe_load(Path("experiments/tabletop/demo_needed.yaml").read_text())
method = next(m for m in raw["grid"]["method"]["method"] if m["type"] == {method!r})
data_dir = Path(tempfile.gettempdir()) / "dcvla_bench_trees_train" / "data_{{}}".format(Path.cwd().name)
with tempfile.TemporaryDirectory() as tmp:
    exp = {{
        "name": "bench_trees_train",
        "output_dir": tmp,
        "backbone": raw["backbone"],
        "method": method,
        "data": {{
            "dataset": str(data_dir / "robot"),
            "demo_dataset": str(data_dir / "demo"),
            "synthetic": {{
                "num_tasks": 2, "episodes_per_task": 3, "image_size": raw["data"]["benchmark"]["image_size"]
            }},
            "cameras": raw["data"]["cameras"],
            "num_workers": 0,
        }},
        "train": {{
            **raw["train"], "steps": {steps}, "warmup_steps": 0, "log_every": 1, "checkpoint_every": 10**6
        }},
    }}
    path = Path(tmp) / "exp.yaml"
    path.write_text(yaml.safe_dump(exp, sort_keys=False))
    (run,) = load_experiment(path)
    train(run, Path(tmp) / "run", progress=False)
    lines = [json.loads(x) for x in (Path(tmp) / "run" / "metrics.jsonl").read_text().splitlines()]
batch = exp["train"]["batch_size"]
seconds = sum(batch / r["samples_per_s"] for r in lines[1:])
print(json.dumps({{"seconds": seconds, "units": batch * (len(lines) - 1),
                  "mixed_precision": exp["train"].get("mixed_precision", "no")}}))
"""

WORKLOADS = {"generate": GENERATE, "render": RENDER, "train": TRAIN}


def _run_in(tree: Path, code: str) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=str(tree) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.setdefault("DCVLA_MESH_CACHE_DIR", str(Path(tempfile.gettempdir()) / "dcvla_bench_meshes"))
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tree, env=env, capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(f"workload failed in {tree} (exit {done.returncode}):\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def bench_trees(
    base: str,
    workload: str,
    rounds: int = 3,
    task: str = "which_push_block",
    size: int = 112,
    slots: int = 2,
    renders: int = 20,
    method: str = "no_demo",
    steps: int = 3,
    repo: Path | None = None,
) -> dict[str, Any]:
    """Time ``workload`` in ``base``'s tree and the current one, alternating; returns medians and ratio.

    Returns:
        ``{"workload", "base", "settings", "rounds": {"base": [...], "current": [...]},
        "units_per_minute": {"base", "current"}, "speedup"}`` (speedup: current over base, from the
        median units per minute).
    """
    if workload not in WORKLOADS:
        raise ValueError(f"unknown workload {workload!r}; known: {', '.join(WORKLOADS)}")
    repo = repo or Path(__file__).resolve().parents[2]
    if workload == "train" and steps < 2:
        raise ValueError(f"--steps: the train workload needs at least 2 (the first is warm-up), got {steps}")
    code = WORKLOADS[workload].format(
        task=task, size=size, slots=slots, renders=renders, method=method, steps=steps
    )
    with tempfile.TemporaryDirectory(prefix="dcvla_base_") as tmp:
        base_tree = Path(tmp) / "tree"
        subprocess.run(
            ["git", "-C", str(repo), "worktree", "add", "--detach", str(base_tree), base],
            check=True,
            capture_output=True,
        )
        try:
            runs: dict[str, list[dict[str, Any]]] = {"base": [], "current": []}
            for _ in range(rounds):
                for name, tree in (("base", base_tree), ("current", repo)):
                    runs[name].append(_run_in(tree, code))
                    print(f"[bench trees] {name}: {json.dumps(runs[name][-1])}", file=sys.stderr, flush=True)
        finally:
            subprocess.run(
                ["git", "-C", str(repo), "worktree", "remove", "--force", str(base_tree)], capture_output=True
            )
    rate = {
        name: statistics.median(60 * r["units"] / r["seconds"] for r in results)
        for name, results in runs.items()
    }
    return {
        "workload": workload,
        "base": base,
        "settings": {
            "task": task,
            "size": size,
            "slots": slots,
            "renders": renders,
            "method": method,
            "steps": steps,
            "rounds": rounds,
        },
        "rounds": runs,
        "units_per_minute": rate,
        "speedup": rate["current"] / rate["base"],
    }
