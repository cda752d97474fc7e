"""The policy server under fire: random malformed requests never break it; many clients, flat memory.

Property-based (hypothesis): random dicts with the protocol's keys, arrays of wrong dtypes and shapes,
huge and negative numbers, msgpack values that are not maps and bytes that are not msgpack. After each
one the same connection still answers a valid request. Then 4 concurrent clients (threads) get only
correct replies, equal to a single client's for the same seed and inputs, while the process's RSS stays
flat.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from framework.serving.client import PolicyClient, ServerError
from framework.serving.codec import packb
from framework.serving.load import load_policy
from framework.serving.server import PolicyServer, ServerThread

KEYS = ["reset", "prompt", "demo", "episode_length", "seed", "images", "state", "executed"]
CAMERAS = [f"observation.images.{c}" for c in ("front", "side", "wrist")]


def rss_mb() -> float:
    """Resident set size of this process (the server runs in a thread of it), MiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # peak, Linux KiB (fallback)


@pytest.fixture(scope="module")
def server(demo_run: Path) -> Iterator[ServerThread]:
    policy, spec = load_policy(demo_run, "cpu", seed=0, max_batch=8)
    thread = ServerThread(PolicyServer(policy, spec, batch_timeout_ms=2)).start()
    yield thread
    thread.stop()


# -------------------------------------------------------------------------------- malformed requests

_numbers = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.none(),
)
_arrays = hnp.arrays(
    dtype=st.sampled_from([np.uint8, np.int64, np.float32, np.float64, np.bool_, np.int8, np.uint16]),
    shape=hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=40),
    elements=None,
    fill=st.nothing(),
)
_huge_arrays = st.sampled_from(
    [
        np.full((3, 64, 64, 3), 255, np.uint8),  # a valid dtype, many frames of another size
        np.full((16,), 1e38, np.float32),
        np.full((8,), -1e30, np.float64),
        np.zeros((0, 32, 32, 3), np.uint8),
        np.zeros((1, 1, 1, 1), np.uint8),
    ]
)
_leaves = st.one_of(_numbers, st.text(max_size=20), st.binary(max_size=40), _arrays, _huge_arrays)
_values = st.recursive(
    _leaves,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.sampled_from(KEYS + CAMERAS) | st.text(max_size=8), inner, max_size=4),
    ),
    max_leaves=8,
)
_image_dicts = st.dictionaries(st.sampled_from([*CAMERAS, "front", "nope"]), _values, max_size=4)
_requests = st.dictionaries(
    st.sampled_from(KEYS) | st.text(max_size=10),
    st.one_of(_values, _image_dicts),
    max_size=len(KEYS),
)
_raw = st.one_of(
    st.binary(max_size=200).map(lambda b: ("bytes", b)),
    st.text(max_size=50).map(lambda t: ("text", t)),
    st.one_of(_values, st.lists(_values, max_size=3)).map(lambda v: ("packed", v)),
    _requests.map(lambda r: ("packed", r)),
)


def _send(client: PolicyClient, kind: str, payload: object) -> bytes | str:
    if kind == "packed":
        return client.send_raw(packb(payload))
    return client.send_raw(payload)


@pytest.fixture(scope="module")
def connection(server: ServerThread) -> Iterator[PolicyClient]:
    with PolicyClient(server.url, timeout_s=60) as client:
        yield client


@settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(message=_raw)
def test_malformed_requests_never_break_the_server(server, connection, episode, message) -> None:
    kind, payload = message
    reply = _send(connection, kind, payload)
    assert isinstance(reply, str | bytes)
    if isinstance(reply, str):
        assert reply.startswith("invalid request: "), reply  # a validation error, not a server error
    (images, state), _ = episode["observations"]
    ok = connection.reset(episode["prompt"], demo=episode["demo"], seed=1, images=images, state=state)
    assert ok["actions"].shape == (16, 7) and np.isfinite(ok["actions"]).all()


def test_fresh_connection_after_garbage(server, episode) -> None:
    (images, state), _ = episode["observations"]
    for junk in (b"\xc1" * 10, b"\x92\x01", packb({"reset": True, "seed": -1}), packb(2**64 - 1)):
        with PolicyClient(server.url, timeout_s=60) as client:
            reply = client.send_raw(junk)
            assert isinstance(reply, str) and reply.startswith("invalid request"), reply
    with PolicyClient(server.url, timeout_s=60) as client:
        reply = client.reset(episode["prompt"], demo=episode["demo"], images=images, state=state)
        assert reply["actions"].shape == (16, 7)
        with pytest.raises(ServerError, match="invalid request"):
            client.request({"images": images, "state": state, "executed": -3})
        assert client.step(images, state)["step"] == 16  # the reset chunk was executed whole


# -------------------------------------------------------------------------------- concurrency, memory


def _episode_replies(url: str, episode: dict, seed: int, requests: int, rss: list | None = None) -> list:
    """One client's action chunks: a reset with the seed, then ``requests - 1`` steps, same observation."""
    (images, state), _ = episode["observations"]
    chunks = []
    with PolicyClient(url, timeout_s=120) as client:
        reply = client.reset(episode["prompt"], demo=episode["demo"], seed=seed, images=images, state=state)
        chunks.append(reply["actions"])
        for i in range(1, requests):
            chunks.append(client.step(images, state, executed=8)["actions"])
            if rss is not None and i in (100, requests - 1):
                rss.append((i, rss_mb()))
    return chunks


def _concurrent(server: ServerThread, episode: dict, clients: int, requests: int) -> dict:
    seeds = [7, 7, 8, 8][:clients]
    reference = {s: _episode_replies(server.url, episode, s, requests) for s in set(seeds)}
    results: dict[int, list] = {}
    errors: list[BaseException] = []
    rss: list = []
    barrier = threading.Barrier(clients)

    def run(i: int) -> None:
        try:
            barrier.wait(timeout=60)
            results[i] = _episode_replies(server.url, episode, seeds[i], requests, rss if i == 0 else None)
        except BaseException as exc:  # reported below
            errors.append(exc)

    start = time.perf_counter()
    threads = [threading.Thread(target=run, args=(i,)) for i in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(600)
    elapsed = time.perf_counter() - start
    assert not errors, errors
    for i in range(clients):
        assert len(results[i]) == requests
        for got, want in zip(results[i], reference[seeds[i]], strict=True):
            assert got.shape == (16, 7) and got.dtype == np.float32 and np.isfinite(got).all()
            np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    return {"elapsed_s": elapsed, "rss": rss}


def test_four_clients_get_correct_replies(server, episode) -> None:
    report = _concurrent(server, episode, clients=4, requests=50)
    print(f"4 x 50 requests in {report['elapsed_s']:.1f} s")


@pytest.mark.slow
def test_four_clients_500_requests_memory_flat(server, episode) -> None:
    report = _concurrent(server, episode, clients=4, requests=500)
    (_, at_100), (_, at_end) = report["rss"]
    print(f"4 x 500 requests in {report['elapsed_s']:.1f} s; RSS {at_100:.1f} -> {at_end:.1f} MiB")
    assert at_end - at_100 < 50, f"RSS grew from {at_100:.1f} to {at_end:.1f} MiB"
