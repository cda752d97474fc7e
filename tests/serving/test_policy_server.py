"""The policy server with our own client: metadata, episodes, errors, batching, equality with predict."""

from __future__ import annotations

import threading
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from framework.core.errors import InvalidInputError
from framework.inference import BatchedPolicy
from framework.serving.client import PolicyClient, ServerError
from framework.serving.codec import packb
from framework.serving.load import load_policy
from framework.serving.server import PolicyServer, ServerThread


def _serve(run: Path, **options: object) -> ServerThread:
    policy, spec = load_policy(run, "cpu", seed=0, max_batch=int(options.get("max_batch", 8)))
    return ServerThread(PolicyServer(policy, spec, **options)).start()


@pytest.fixture
def server(demo_run: Path) -> Iterator[ServerThread]:
    thread = _serve(demo_run, batch_timeout_ms=5)
    yield thread
    thread.stop()


def _reference_chunks(
    run: Path, episode: dict, seed: int, executed: list[int | None], episode_length: int | None = None
) -> list[np.ndarray]:
    """Chunks of ``BatchedPolicy.predict`` for the episode, the demo sampled as training samples it."""
    policy = BatchedPolicy.from_run(run, seed=0)
    video = episode["demo"]
    idx = np.round(np.linspace(0, len(video) - 1, 4)).astype(np.int64)  # vid2robot tiny: 4 frames
    frames = video[idx].transpose(0, 3, 1, 2)
    session = policy.start(episode["prompt"], frames, episode_length=episode_length, seed=seed)
    cams = sorted(episode["observations"][0][0])
    chunks = []
    for (images, state), n in zip(episode["observations"], executed, strict=True):
        stacked = np.stack([images[c].transpose(2, 0, 1) for c in cams])[None]
        chunks.append(policy.predict([session], stacked, state[None], [n])[0])
    return chunks


def test_metadata_on_connect(server: ServerThread, demo_run: Path) -> None:
    with PolicyClient(server.url) as client:
        meta = client.metadata
    assert meta["protocol"] == "dcvla-policy" and meta["protocol_version"] == 1
    assert meta["run"] == "served_vid2robot" and meta["method"] == "vid2robot"
    assert meta["checkpoint"].endswith("step_00000002") and meta["checkpoint_step"] == 2
    assert (meta["action_horizon"], meta["action_dim"], meta["state_dim"]) == (16, 7, 8)
    assert meta["cameras"] == [f"observation.images.{c}" for c in ("front", "side", "wrist")]
    assert meta["camera_aliases"]["front"] == "observation.images.front"
    assert meta["image_size"] == [32, 32]
    assert meta["needs_demo"] and meta["demo_mode"] == "uniform" and meta["demo_num_frames"] == 4
    with urllib.request.urlopen(f"http://127.0.0.1:{server.port}/healthz", timeout=10) as reply:
        assert reply.status == 200


def test_reset_with_demo_then_steps_match_batched_policy(
    server: ServerThread, demo_run: Path, episode
) -> None:
    (images0, state0), (images1, state1) = episode["observations"]
    with PolicyClient(server.url) as client:
        info = client.reset(episode["prompt"], demo=episode["demo"], seed=5, episode_length=40)
        assert info["reset"] and info["episode"] == 1 and info["step"] == 0 and info["demo_frames"] == 4
        short = {k.rsplit(".", 1)[-1]: v for k, v in images0.items()}  # "front" for observation.images.front
        first = client.step(short, state0, executed=4)
        second = client.step(images1, state1)
    assert first["actions"].shape == (16, 7) and first["actions"].dtype == np.float32
    assert (first["step"], second["step"]) == (0, 4)
    assert first["server_timing"]["batch_size"] == 1 and first["server_timing"]["infer_ms"] > 0
    expected = _reference_chunks(demo_run, episode, seed=5, executed=[4, None], episode_length=40)
    np.testing.assert_array_equal(first["actions"], expected[0])
    np.testing.assert_array_equal(second["actions"], expected[1])


def test_reset_with_observation_answers_actions_and_restarts(server: ServerThread, episode) -> None:
    (images, state), _ = episode["observations"]
    with PolicyClient(server.url) as client:
        client.reset(episode["prompt"], demo=episode["demo"], seed=1)
        client.step(images, state)
        again = client.reset(episode["prompt"], demo=episode["demo"], seed=1, images=images, state=state)
        assert again["reset"] and again["episode"] == 2 and again["step"] == 0
        assert again["actions"].shape == (16, 7)
        assert client.step(images, state)["step"] == 16  # the new episode advanced by H, not the old one
        big = {k: np.repeat(np.repeat(v, 2, axis=0), 2, axis=1) for k, v in images.items()}  # 64x64
        assert client.step(big, state)["actions"].shape == (16, 7)  # same aspect ratio: resized


def test_malformed_requests_get_errors_and_the_connection_stays_up(server: ServerThread, episode) -> None:
    (images, state), _ = episode["observations"]
    demo = episode["demo"]
    with PolicyClient(server.url) as client:
        with pytest.raises(ServerError, match="no episode on this connection"):
            client.step(images, state)  # a step before any reset
        bad_resets = [
            ({"reset": True, "prompt": "go"}, "demo: missing"),
            ({"reset": True, "prompt": "go", "demo": demo.astype(np.float32)}, "demo: expected"),
        ]
        for message, expected in bad_resets:
            with pytest.raises(ServerError, match=expected):
                client.request(message)
        client.reset(episode["prompt"], demo=demo, seed=2)
        narrow = {**images, "observation.images.front": images["observation.images.front"][:, :16]}
        bad_steps = [
            ({"images": images}, "state: missing"),
            ({"images": images, "state": state[:5]}, r"state: .*got shape \(5,\)"),
            ({"images": images, "state": state.astype(np.int64)}, "state: .*dtype int64"),
            ({"images": narrow, "state": state}, r"images\['observation.images.front'\]: .*aspect ratio"),
            ({"images": images, "state": state, "executed": 40}, r"executed: .*\[0, 16\]"),
            ({"images": images, "state": state, "extra": 1}, "extra: unknown key"),
        ]
        for message, expected in bad_steps:
            with pytest.raises(ServerError, match=f"^invalid request: {expected}"):
                client.request(message)
        assert client.send_raw(b"\xc1\x00").startswith("invalid request: not a msgpack message")
        assert client.send_raw("hello").startswith("invalid request: expected a binary msgpack message")
        assert client.send_raw(packb([1, 2])).startswith("invalid request: expected a msgpack map")
        reply = client.step(images, state)  # rejected requests changed nothing: still step 0 of episode 1
        assert reply["step"] == 0 and reply["actions"].shape == (16, 7)


def test_concurrent_clients_are_batched_without_changing_actions(demo_run: Path, episode) -> None:
    thread = _serve(demo_run, max_batch=2, batch_timeout_ms=5000)
    (images, state), _ = episode["observations"]
    replies: dict[int, dict] = {}
    barrier = threading.Barrier(2)
    try:
        clients = [PolicyClient(thread.url, timeout_s=60) for _ in range(2)]
        for seed, client in enumerate(clients):
            client.reset(episode["prompt"], demo=episode["demo"], seed=seed)

        def step(i: int) -> None:
            barrier.wait(timeout=30)
            replies[i] = clients[i].step(images, state)

        workers = [threading.Thread(target=step, args=(i,)) for i in range(2)]
        for w in workers:
            w.start()
        for w in workers:
            w.join(60)
        for client in clients:
            client.close()
        assert thread.server.batcher.batch_sizes[2] == 1  # one forward pass answered both
    finally:
        thread.stop()
    assert [replies[i]["server_timing"]["batch_size"] for i in range(2)] == [2, 2]
    for seed in range(2):
        (expected,) = _reference_chunks(
            demo_run, {**episode, "observations": [(images, state)]}, seed, [None]
        )
        np.testing.assert_allclose(replies[seed]["actions"], expected, rtol=1e-5, atol=1e-6)
    assert not np.allclose(replies[0]["actions"], replies[1]["actions"])  # each episode has its own noise


def test_a_checkpoint_directory_serves_that_checkpoint(demo_run: Path) -> None:
    from framework.core.errors import InvalidInputError
    from framework.rundir.checkpoint import locate_run_checkpoint

    _, spec = load_policy(demo_run / "checkpoints" / "step_00000001", "cpu")
    assert spec.step == 1 and spec.checkpoint.endswith("step_00000001")
    assert locate_run_checkpoint(demo_run) == (demo_run, demo_run / "checkpoints" / "step_00000002")
    with pytest.raises(InvalidInputError, match="no checkpoint found"):
        locate_run_checkpoint(demo_run / "checkpoints")


def test_methods_without_demo_ignore_a_sent_demo(no_demo_run: Path, episode) -> None:
    (images, state), _ = episode["observations"]
    with _serve(no_demo_run) as thread, PolicyClient(thread.url) as client:
        assert not client.metadata["needs_demo"] and client.metadata["demo_mode"] == "none"
        assert not client.reset(episode["prompt"])["demo_ignored"]
        info = client.reset(episode["prompt"], demo=episode["demo"], images=images, state=state)
        assert info["demo_ignored"] and info["demo_frames"] == 0 and info["actions"].shape == (16, 7)


def test_bf16_weights_serve_chunks_close_to_fp32(demo_run: Path, episode) -> None:
    policy, spec = load_policy(demo_run, "cpu", seed=0, weights_dtype="bf16")
    assert all(p.dtype == torch.bfloat16 for p in policy.policy.parameters())
    (images0, state0), _ = episode["observations"]
    with ServerThread(PolicyServer(policy, spec)) as thread, PolicyClient(thread.url) as client:
        client.reset(episode["prompt"], demo=episode["demo"], seed=5, episode_length=40)
        reply = client.step(images0, state0, executed=4)
    assert reply["actions"].dtype == np.float32 and np.isfinite(reply["actions"]).all()
    expected = _reference_chunks(demo_run, episode, seed=5, executed=[4, None], episode_length=40)[0]
    scale = np.abs(expected).max()
    assert np.abs(reply["actions"] - expected).max() <= 0.05 * scale  # bf16 rounding, not another policy
    with pytest.raises(InvalidInputError, match="--weights-dtype"):
        load_policy(demo_run, "cpu", weights_dtype="int8")


def test_camera_size_comes_from_the_checkpoint_without_the_dataset(demo_run: Path, tmp_path: Path) -> None:
    import json
    import shutil

    from framework.rundir.checkpoint import META_FILE

    run = tmp_path / "moved_run"
    shutil.copytree(demo_run, run)
    for meta_path in run.glob(f"checkpoints/*/{META_FILE}"):
        meta = json.loads(meta_path.read_text())
        assert meta["camera_size"] == [32, 32]  # recorded at training
        meta["dataset"] = str(tmp_path / "no_such_dataset")  # the training data is not on this machine
        meta_path.write_text(json.dumps(meta))
    _, spec = load_policy(run, "cpu")
    assert spec.image_size == (32, 32)
