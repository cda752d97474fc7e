"""RoboCasa-DC evaluation client: RoboCasa v0.2 kitchens driven by a ``dcvla serve`` policy.

Runs in RoboCasa's own Python environment (robocasa v0.2, robosuite as RoboCasa pins it, numpy 1.23,
openpi-client; see docs/robocasa.md). It does not import dcvla. Per episode: create the evaluation env as
RoboCasa v0.2's ``create_eval_env`` does (object split "B", the five (layout, style) pairs, seed), send
one reset with the instruction (``ep_meta["lang"]``) and the seed's demo video, then step: each reply's
``(H, A)`` chunk is applied for ``executed`` steps before the next request. Records and the summary are
written exactly as ``dcvla eval`` writes them (``RUN_DIR/eval/{settings.json, episodes.jsonl,
summary.json}``) so ``dcvla table`` reads them unchanged; a rerun skips the episodes already recorded.

    python scripts/robocasa_client.py --run-dir outputs/table1/method=seetraceact,... \
        --demos /data/robocasa_dc/eval/demos_gr1 --demo-kind cross \
        --tasks CloseDrawer TurnOffSinkFaucet --episodes 50 --port 8000

A server started with ``--api-key`` (or ``DCVLA_API_KEY``) needs the same key here: ``--api-key KEY``, or
``DCVLA_API_KEY`` in the client's environment.

The simulator side is the small :class:`Simulator` interface, so the protocol loop runs (and is tested)
without RoboCasa.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

EVAL_SEEDS = tuple(range(50))  # = framework.benchmarks.robocasa_dc.EVAL_SEEDS (kept import-free)
HORIZONS = {  # RoboCasa v0.2 dataset-registry horizons (= framework/benchmarks/robocasa_dc/tasks.py)
    "CloseDoubleDoor": 700, "CoffeePressButton": 300, "CoffeeServeMug": 600, "CoffeeSetupMug": 600,
    "OpenDoubleDoor": 1000, "PnPCounterToMicrowave": 600, "PnPCounterToSink": 700,
}  # fmt: skip
DEFAULT_HORIZON = 500  # every other task
API_KEY_ENV = "DCVLA_API_KEY"  # = framework.serving.auth.API_KEY_ENV: the server's key, read by both sides
CAMERAS = {  # policy camera key -> RoboCasa camera (GR00T's single_panda_gripper video keys)
    "observation.images.left_view": "robot0_agentview_left",
    "observation.images.right_view": "robot0_agentview_right",
    "observation.images.wrist_view": "robot0_eye_in_hand",
}
LAYOUT_AND_STYLE_IDS = ((1, 1), (2, 2), (4, 4), (6, 9), (7, 10))  # v0.2 create_eval_env
RECORD_KEYS = ("task", "seed", "seed_index", "demos", "success", "steps", "wall_s", "failure")


class Simulator(Protocol):
    """The env side of the loop (RoboCasa here; a tabletop env in the tests)."""

    def reset(self, task: str, seed: int) -> tuple[dict[str, Any], str]:
        """Start an episode; returns ``({"images": {key: (H, W, 3) uint8}, "state": (S,)}, prompt)``."""

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], bool]:
        """Apply one ``(A,)`` action; returns the next observation and whether the task is solved."""

    def close(self) -> None:
        """Release the env."""


# (task, seed) -> demo video (T, H, W, 3) uint8, or {camera key: video} (the server keeps the task's view)
DemoSource = Callable[[str, int], "np.ndarray | dict[str, np.ndarray]"]


# ------------------------------------------------------------------------------------------ RoboCasa


def _require_robocasa() -> Any:
    try:
        import robocasa  # noqa: F401  (registers the kitchen envs with robosuite)
        import robosuite
    except ImportError as exc:
        raise SystemExit(
            f"robocasa_client: cannot import {exc.name!r}. Install RoboCasa v0.2 in its own venv: "
            "git clone -b v0.2 https://github.com/robocasa/robocasa && pip install -e robocasa "
            "(plus robosuite>=1.5 and openpi-client; see docs/robocasa.md)"
        ) from exc
    except AssertionError as exc:  # robocasa v0.2 asserts its pins at import
        raise SystemExit(
            f"robocasa_client: robocasa refused its environment ({exc}); v0.2 needs mujoco==3.2.6, "
            "numpy 1.23.x and robosuite>=1.5 (docs/robocasa.md)"
        ) from exc
    return robosuite


class RoboCasaSimulator:
    """RoboCasa v0.2 kitchens as ``create_eval_env`` builds them (PandaOmron, 128x128, object split B).

    The state is GR00T's PandaOmron layout (16): base position 3, base quaternion 4, base-to-eef
    position 3, base-to-eef quaternion 4, gripper qpos 2. Actions are GR00T's (12): base motion 4
    (base 3, torso 1), control mode 1, eef position 3, eef rotation 3, gripper 1.
    """

    def __init__(self, image_size: int = 128) -> None:
        self.robosuite = _require_robocasa()
        self.image_size = image_size
        self.env: Any = None

    def reset(self, task: str, seed: int) -> tuple[dict[str, Any], str]:
        """A fresh evaluation env of ``task`` at ``seed``; the prompt is ``ep_meta["lang"]``."""
        self.close()
        try:
            self.env = self.robosuite.make(
                env_name=task,
                robots="PandaOmron",
                camera_names=list(CAMERAS.values()),
                camera_widths=self.image_size,
                camera_heights=self.image_size,
                has_renderer=False,
                has_offscreen_renderer=True,
                ignore_done=True,
                use_object_obs=True,
                use_camera_obs=True,
                camera_depths=False,
                seed=seed,
                obj_instance_split="B",
                layout_and_style_ids=LAYOUT_AND_STYLE_IDS,
                translucent_robot=False,
            )
        except (OSError, FileNotFoundError) as exc:
            raise SystemExit(
                f"robocasa_client: {task}: missing RoboCasa asset ({exc}); run "
                "`python robocasa/scripts/download_kitchen_assets.py` and "
                "`python robocasa/scripts/setup_macros.py`"
            ) from exc
        obs = self.env.reset()
        return self._obs(obs), str(self.env.get_ep_meta().get("lang", task))

    def _obs(self, obs: dict[str, Any]) -> dict[str, Any]:
        images = {key: np.ascontiguousarray(obs[f"{cam}_image"][::-1]) for key, cam in CAMERAS.items()}
        state = np.concatenate(
            [obs[k] for k in ("robot0_base_pos", "robot0_base_quat", "robot0_base_to_eef_pos",
                              "robot0_base_to_eef_quat", "robot0_gripper_qpos")]
        ).astype(np.float32)  # fmt: skip
        return {"images": images, "state": state}

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], bool]:
        """Apply one GR00T-layout action (12,) through the composite controller."""
        a = np.asarray(action, dtype=np.float64)
        parts = {
            "right": a[5:11],
            "right_gripper": a[11:12],
            "base": a[0:3],
            "torso": a[3:4],
            "base_mode": a[4:5],
        }
        obs, _, _, _ = self.env.step(self.env.robots[0].create_action_vector(parts))
        return self._obs(obs), bool(self.env._check_success())

    def close(self) -> None:
        """Close the current env, if any."""
        if self.env is not None:
            self.env.close()
            self.env = None


def video_demo_source(root: Path) -> DemoSource:
    """Demos as mp4 files (read with imageio, which RoboCasa installs).

    ``ROOT/<task>/seed_<seed:03d>.mp4``: one view, sent as it is; else ``ROOT/<task>/seed_<seed:03d>/<camera
    key>.mp4``: every view, sent as ``{camera key: video}``, and the server keeps the one training read for
    the task (the run's ``data.demo_cameras``, else its default demo camera).
    """

    def read(path: Path) -> np.ndarray:
        import imageio.v2 as imageio

        return np.stack(list(imageio.get_reader(path)))

    def load(task: str, seed: int) -> np.ndarray | dict[str, np.ndarray]:
        path = root / task / f"seed_{seed:03d}.mp4"
        if path.is_file():
            return read(path)
        views = sorted(path.with_suffix("").glob("*.mp4"))
        if not views:
            raise SystemExit(
                f"robocasa_client: {path}: no demo video for task {task}, seed {seed}, nor views "
                f"{path.with_suffix('')}/<camera>.mp4 (docs/robocasa.md)"
            )
        return {view.stem: read(view) for view in views}

    return load


# ------------------------------------------------------------------------------------------ records


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def read_records(path: Path) -> list[dict[str, Any]]:
    """``episodes.jsonl`` records (a half-written last line from a kill is truncated away)."""
    if not path.is_file():
        return []
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end < len(data):
        with open(path, "r+b") as handle:
            handle.truncate(end)
    records = [json.loads(line) for line in data[:end].decode().splitlines() if line.strip()]
    for number, record in enumerate(records, 1):
        missing = [k for k in RECORD_KEYS if k not in record]
        if missing:
            raise SystemExit(f"robocasa_client: {path}: line {number} lacks {missing}")
    return records


def check_settings(eval_dir: Path, settings: dict[str, Any], overwrite: bool) -> None:
    """Resume under the same settings, refuse other ones (unless ``overwrite``), as ``dcvla eval`` does."""
    path = eval_dir / "settings.json"
    previous = json.loads(path.read_text()) if path.is_file() else None
    if previous == settings and not overwrite:
        return
    if previous is not None and not overwrite:
        raise SystemExit(
            f"robocasa_client: {path}: {eval_dir} holds an evaluation with other settings ({previous}); "
            "rerun with the same settings to resume, or --overwrite to start over"
        )
    for name in ("episodes.jsonl", "summary.json"):
        (eval_dir / name).unlink(missing_ok=True)
    _atomic_write(path, json.dumps(settings, indent=2) + "\n")


def summarize(
    run_dir: Path, settings: dict[str, Any], records: Sequence[dict[str, Any]], complete: bool
) -> dict:
    """``summary.json`` in ``dcvla eval``'s format (framework/evaluation/records.py).

    RoboCasa-DC evaluates its split's unseen tasks, so every task is ``"unseen"`` unless a record says
    otherwise.
    """

    def empty() -> dict[str, Any]:
        return {"split": "unseen", "episodes": 0, "successes": 0, "success_rate": None, "failures": {}}

    tasks = {t: empty() for t in settings["tasks"]}
    for r in records:
        entry = tasks.setdefault(r["task"], empty())
        if r["task"] not in settings["tasks"] and r.get("split") in ("seen", "unseen"):
            entry["split"] = r["split"]
        entry["episodes"] += 1
        entry["successes"] += int(bool(r["success"]))
        if r["failure"] is not None:
            parts = r["failure"].split(": ", 2)
            kind = ": ".join(parts[:2]) if parts[0] == "error" else r["failure"]
            entry["failures"][kind] = entry["failures"].get(kind, 0) + 1
    splits: dict[str, dict[str, Any]] = {}
    for task, entry in tasks.items():
        if entry["episodes"]:
            entry["success_rate"] = entry["successes"] / entry["episodes"]
        pooled = splits.setdefault(entry["split"], {"tasks": [], "episodes": 0, "successes": 0})
        pooled["tasks"].append(task)
        pooled["episodes"] += entry["episodes"]
        pooled["successes"] += entry["successes"]
    for pooled in splits.values():
        pooled["success_rate"] = pooled["successes"] / pooled["episodes"] if pooled["episodes"] else None
    return {
        "run_dir": str(run_dir),
        "checkpoint_step": settings["checkpoint_step"],
        "demos": settings["demos"],
        "complete": complete,
        "settings": settings,
        "episodes": sum(e["episodes"] for e in tasks.values()),
        "successes": sum(e["successes"] for e in tasks.values()),
        "tasks": tasks,
        "splits": dict(sorted(splits.items(), key=lambda item: item[0] != "seen")),
    }


# ------------------------------------------------------------------------------------------ the loop


def run_episode(
    policy: Any,
    sim: Simulator,
    task: str,
    seed: int,
    demo: np.ndarray | dict[str, np.ndarray],
    max_steps: int,
    executed: int,
) -> tuple[bool, int]:
    """One episode: a reset with prompt, task and demo, then chunks of ``executed`` actions until the end.

    The task name travels with the reset: with a multi-view demo it picks the view (``data.demo_cameras``).

    Returns:
        ``(success, steps)``.
    """
    obs, prompt = sim.reset(task, seed)
    # no episode_length: the step limit (the task horizon) is not the expected episode length, and a
    # progress-mapped demo index would advance about 2x slower than in training (UniSkill, issue 17)
    policy.infer({"reset": True, "prompt": prompt, "task": task, "demo": demo, "seed": seed})
    steps, success = 0, False
    while steps < max_steps and not success:
        n = min(executed, max_steps - steps)
        reply = policy.infer({"images": obs["images"], "state": obs["state"], "executed": n})
        for action in np.asarray(reply["actions"])[:n]:
            obs, success = sim.step(action)
            steps += 1
            if success:
                break
    return success, steps


def evaluate(
    policy: Any,
    sim: Simulator,
    demos: DemoSource,
    run_dir: Path,
    tasks: Sequence[str],
    demo_kind: str,
    episodes: int = len(EVAL_SEEDS),
    executed: int = 8,
    max_steps: int | None = None,
    overwrite: bool = False,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Evaluate every (task, seed) without a record; write records and the summary; return the summary."""
    meta = policy.get_server_metadata()
    if executed > int(meta["action_horizon"]):
        raise SystemExit(
            f"robocasa_client: --executed {executed} exceeds the policy's H = {meta['action_horizon']}"
        )
    settings = {
        "checkpoint_step": int(meta["checkpoint_step"]),
        "demos": demo_kind,
        "tasks": list(tasks),
        "episodes": episodes,
        "executed_steps": executed,
        "max_steps": max_steps,
        "seed": 0,
        "benchmark": "robocasa_dc",
    }
    eval_dir = run_dir / "eval"
    check_settings(eval_dir, settings, overwrite)
    records = read_records(eval_dir / "episodes.jsonl")
    done = {(r["task"], r["seed_index"]) for r in records}
    wanted = [(t, i) for t in tasks for i in range(episodes)]
    try:
        with open(eval_dir / "episodes.jsonl", "a") as out:
            for task, index in wanted:
                if (task, index) in done:
                    continue
                seed = EVAL_SEEDS[index] if index < len(EVAL_SEEDS) else index
                limit = max_steps or HORIZONS.get(task, DEFAULT_HORIZON)
                started, failure = time.perf_counter(), None
                try:
                    success, steps = run_episode(policy, sim, task, seed, demos(task, seed), limit, executed)
                    failure = None if success else "timeout"
                except Exception as exc:  # one broken episode is recorded, the rest still run
                    success, steps, failure = False, 0, f"error: {type(exc).__name__}: {exc}"
                record = {
                    "task": task, "seed": seed, "seed_index": index, "demos": demo_kind, "success": success,
                    "steps": steps, "wall_s": round(time.perf_counter() - started, 3), "failure": failure,
                }  # fmt: skip
                out.write(json.dumps(record) + "\n")
                out.flush()
                os.fsync(out.fileno())
                records.append(record)
                log(f"{task} seed {seed}: {'success' if success else failure} in {steps} steps")
    finally:
        complete = {(r["task"], r["seed_index"]) for r in records} >= set(wanted)
        summary = summarize(
            run_dir, settings, [r for r in records if (r["task"], r["seed_index"]) in set(wanted)], complete
        )
        _atomic_write(eval_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def connect(host: str, port: int, api_key: str | None) -> Any:
    """openpi-client's websocket policy for the ``dcvla serve`` at ``host:port``.

    Args:
        host: The server's host.
        port: Its port.
        api_key: The server's key (``dcvla serve --api-key`` / ``DCVLA_API_KEY``); None for a server
            without one. openpi-client sends it as ``Authorization: Api-Key <key>``.
    """
    try:
        from openpi_client.websocket_client_policy import WebsocketClientPolicy
    except ImportError as exc:
        raise SystemExit("robocasa_client: pip install openpi-client==0.1.2 typing_extensions") from exc
    return WebsocketClientPolicy(host, port, api_key=api_key)


def parse_args(
    argv: Sequence[str] | None = None, environ: dict[str, str] | None = None
) -> argparse.Namespace:
    """The command line; ``--api-key`` defaults to ``DCVLA_API_KEY`` of ``environ`` (None: ``os.environ``)."""
    env = os.environ if environ is None else environ
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run-dir", required=True, help="the served run's directory (records go to RUN_DIR/eval)")
    p.add_argument("--demos", required=True, help="demo videos: DIR/<task>/seed_<seed:03d>.mp4")
    p.add_argument("--demo-kind", choices=["same", "cross"], required=True, help="Panda or GR1 demos")
    p.add_argument("--tasks", nargs="+", required=True, help="RoboCasa v0.2 task names")
    p.add_argument("--episodes", type=int, default=len(EVAL_SEEDS), help="evaluation seeds per task")
    p.add_argument("--executed", type=int, default=8, help="actions of each H-step chunk executed")
    p.add_argument("--max-steps", type=int, help="step limit (default: each task's RoboCasa horizon)")
    p.add_argument("--host", default="127.0.0.1", help="dcvla serve host")
    p.add_argument("--port", type=int, default=8000, help="dcvla serve port")
    p.add_argument(
        "--api-key",
        default=env.get(API_KEY_ENV) or None,
        help=f"the server's key (default: ${API_KEY_ENV}; none: a server started without one)",
    )
    p.add_argument("--overwrite", action="store_true", help="discard an evaluation with other settings")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: evaluate a served policy on RoboCasa-DC tasks."""
    args = parse_args(argv)
    policy = connect(args.host, args.port, args.api_key)
    sim = RoboCasaSimulator()
    try:
        summary = evaluate(
            policy, sim, video_demo_source(Path(args.demos)), Path(args.run_dir), args.tasks, args.demo_kind,
            args.episodes, args.executed, args.max_steps, args.overwrite,
        )  # fmt: skip
    finally:
        sim.close()
    print(
        f"{summary['successes']}/{summary['episodes']} successes; {Path(args.run_dir) / 'eval/summary.json'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
