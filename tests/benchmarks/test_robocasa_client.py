"""scripts/robocasa_client.py: its protocol loop drives a real ``dcvla serve`` (tabletop env as simulator)."""

from __future__ import annotations

import importlib.util
import json
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import REPO, write_experiment

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _load_client():
    spec = importlib.util.spec_from_file_location("robocasa_client", REPO / "scripts/robocasa_client.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class TabletopSimulator:
    """The client's Simulator on the tabletop env, cameras and state fitted to the served policy."""

    def __init__(self, cameras: list[str], state_dim: int, action_dim: int) -> None:
        from framework.benchmarks.tabletop.env import TabletopEnv

        self.env = TabletopEnv("pick_block", cameras=("front", "side", "wrist"), image_size=32)
        self.cameras, self.state_dim, self.action_dim = cameras, state_dim, action_dim
        self.seeds: list[int] = []

    def _obs(self, obs: dict) -> dict:
        images = {key: obs["images"][key.rsplit(".", 1)[-1]] for key in self.cameras}
        state = np.zeros(self.state_dim, np.float32)
        n = min(self.state_dim, len(obs["state"]))
        state[:n] = obs["state"][:n]
        return {"images": images, "state": state}

    def reset(self, task: str, seed: int) -> tuple[dict, str]:
        self.seeds.append(seed)
        obs, _ = self.env.reset(seed=seed)
        return self._obs(obs), f"{task}: pick up the block"

    def step(self, action: np.ndarray) -> tuple[dict, bool]:
        a = np.zeros(self.env.action_space.shape, np.float32)
        n = min(len(a), len(action))
        a[:n] = np.clip(action[:n], -1, 1)
        obs, _, _, _, info = self.env.step(a)
        return self._obs(obs), bool(info["success"])

    def close(self) -> None:
        self.env.close()


class ServedPolicy:
    """``infer`` / ``get_server_metadata`` (openpi-client's interface) over dcvla's own PolicyClient."""

    def __init__(self, host: str, port: int) -> None:
        from framework.serving.client import PolicyClient

        self.client = PolicyClient(host, port)
        self.requests: list[dict] = []

    def get_server_metadata(self) -> dict:
        return self.client.metadata

    def infer(self, message: dict) -> dict:
        kept = ("reset", "prompt", "task", "executed")
        self.requests.append({k: v for k, v in message.items() if k in kept})
        return self.client.request(message)


def _serve(run_dir: Path) -> tuple[subprocess.Popen, int]:
    server = subprocess.Popen(
        [sys.executable, "-m", "framework.cli", "serve", str(run_dir), "--port", "0", "--device", "cpu"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in server.stdout], daemon=True).start()
    deadline, seen = time.monotonic() + 90, []
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=1)
        except queue.Empty:
            continue
        seen.append(line)
        found = re.search(r" on ws://([^:\s]+):(\d+)", line)
        if found:
            return server, int(found.group(2))
    server.kill()
    raise AssertionError("dcvla serve did not report its address:\n" + "".join(seen))


def test_client_loop_against_dcvla_serve_writes_eval_records(tmp_path: Path, tiny_datasets) -> None:
    from framework.config.loader import load_experiment
    from framework.results.summary import load_eval_summary
    from framework.training.loop import train

    (run,) = load_experiment(
        write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=2, checkpoint_every=2)
    )
    run_dir = tmp_path / "run"
    train(run, run_dir, progress=False)
    client = _load_client()
    source = (REPO / "scripts/robocasa_client.py").read_text()
    assert not re.search(
        r"^\s*(from|import) (framework|methods|backbones)\b", source, re.M
    )  # no dcvla import
    server, port = _serve(run_dir)
    try:
        policy = ServedPolicy("127.0.0.1", port)
        meta = policy.get_server_metadata()
        sim = TabletopSimulator(meta["cameras"], int(meta["state_dim"]), int(meta["action_dim"]))
        demo = np.zeros((6, 32, 32, 3), np.uint8)
        tasks = ["CloseDrawer", "TurnOffStove"]
        kwargs = dict(tasks=tasks, demo_kind="cross", episodes=2, executed=4, max_steps=6, log=lambda _: None)
        summary = client.evaluate(policy, sim, lambda task, seed: demo, run_dir, **kwargs)
        resets = [r for r in policy.requests if r.get("reset")]
        assert len(resets) == 4 and resets[0]["prompt"] == "CloseDrawer: pick up the block"
        # the task name travels with the reset (it picks the view of a multi-view demo: data.demo_cameras)
        assert [r["task"] for r in resets] == ["CloseDrawer", "CloseDrawer", "TurnOffStove", "TurnOffStove"]
        assert [r["executed"] for r in policy.requests[1:3]] == [4, 2]  # 6 steps: a chunk of 4, then 2
        assert sim.seeds == [0, 1, 0, 1]

        # resumable: a rerun with the same settings runs nothing new
        again = client.evaluate(policy, sim, lambda task, seed: demo, run_dir, **kwargs)
        assert len([r for r in policy.requests if r.get("reset")]) == 4 and again["episodes"] == 4
        sim.close()
    finally:
        server.send_signal(signal.SIGTERM)
        server.wait(timeout=60)

    from framework.evaluation import records as rec

    records = rec.read_records(run_dir / "eval/episodes.jsonl")
    assert len(records) == 4 and all(set(rec.RECORD_KEYS) <= set(r) for r in records)
    assert {(r["task"], r["seed_index"]) for r in records} == {(t, i) for t in tasks for i in range(2)}
    assert all(r["steps"] <= 6 and r["demos"] == "cross" for r in records)
    on_disk = json.loads((run_dir / "eval/summary.json").read_text())
    assert on_disk == summary == again and on_disk["complete"] and on_disk["checkpoint_step"] == 2
    assert rec.summarize(run_dir, on_disk["settings"], tasks, records, True) == on_disk  # dcvla eval's format
    read = load_eval_summary(run_dir)
    assert read.complete and read.episodes == 4 and set(read.tasks) == set(tasks)


def test_the_api_key_reaches_openpi_client_from_the_flag_or_the_environment(monkeypatch) -> None:
    import types

    from framework.serving.auth import API_KEY_ENV

    client = _load_client()
    assert client.API_KEY_ENV == API_KEY_ENV  # the two sides read one variable
    base = ["--run-dir", "r", "--demos", "d", "--demo-kind", "cross", "--tasks", "CloseDrawer"]
    assert client.parse_args(base, environ={}).api_key is None
    assert client.parse_args(base, environ={API_KEY_ENV: "from-env"}).api_key == "from-env"
    assert (
        client.parse_args([*base, "--api-key", "flag"], environ={API_KEY_ENV: "from-env"}).api_key == "flag"
    )
    opened = []

    class FakeWebsocketClientPolicy:  # records what openpi-client would be given
        def __init__(self, host, port=None, api_key=None) -> None:
            opened.append((host, port, api_key))

    module = types.ModuleType("openpi_client.websocket_client_policy")
    module.WebsocketClientPolicy = FakeWebsocketClientPolicy
    monkeypatch.setitem(sys.modules, "openpi_client", types.ModuleType("openpi_client"))
    monkeypatch.setitem(sys.modules, "openpi_client.websocket_client_policy", module)
    client.connect("10.0.0.2", 8001, "secret")
    assert opened == [("10.0.0.2", 8001, "secret")]
