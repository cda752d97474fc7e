"""``dcvla bench serve``: step latency and throughput through ``openpi-client`` vs in-process inference.

Each method's policy is built as ``bench infer`` builds it (:mod:`framework.perf.setup`), saved as a run
(``config.yaml`` + checkpoint) and loaded back by :func:`framework.serving.load.load_policy`, as
``dcvla serve`` loads a run; a :class:`~framework.serving.server.PolicyServer` then serves it on a free
localhost port from a background thread (:class:`~framework.serving.server.ServerThread`). Clients are
openpi-client's own ``WebsocketClientPolicy`` in subprocesses of the openpi-client venv
(:mod:`framework.serving.openpi_env`, :mod:`framework.perf.openpi_client_loop`). Every request is one
step for the same observation (the action chunk planned at step 0).

Two phases, each timed in interleaved rounds after warm-up rounds (medians reported):

1. **latency**, one connected client: per round, ``calls`` chunks through ``BatchedPolicy.predict``
   ("in_process"), ``calls`` through the server's own decode + validation + predict + encode without the
   network ("in_process_codec"), then ``calls`` round trips of the client ("client"). Reported: median and
   p90 per variant, ``overhead_ms`` (client - in_process medians), ``client_over_in_process``.
2. **throughput**, ``clients`` connected clients: per round, ``clients x requests`` chunks one after
   another in process ("in_process_sequential"), the same chunks as ``requests`` in-process batches of
   ``clients`` sessions ("in_process_batched", what batching can give at best), then every client making
   ``requests`` requests at once ("server", batched by :mod:`framework.serving.batcher`). Reported:
   requests/s of each and the server's over the two in-process ones, the server's batch sizes.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import statistics
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from framework.perf.measure import interleaved_rounds, interleaved_times, percentile, ratio
from framework.perf.openpi_clients import OpenpiClient, client_python, open_clients
from framework.perf.report import fmt, print_table
from framework.perf.setup import (
    BASELINE,
    FULL_DATA,
    QUICK_DATA,
    FromSizes,
    Subject,
    baseline_first,
    build_subject,
    demo_input,
    experiment,
    method_section,
)
from framework.serving.model_thread import ModelThread

if TYPE_CHECKING:
    from framework.inference import BatchedPolicy, EpisodeSession
    from framework.serving.server import PolicyServer
    from framework.serving.spec import ServingSpec

DEFAULT_METHODS = (BASELINE, "seetraceact")
TARGETS: dict[str, float] = {}  # none set for serving yet (docs/performance.md "Targets")
QUIET_LOGGERS = ("websockets", "framework.serving.server")  # a line per connection at INFO


@dataclass(frozen=True)
class ServeBenchConfig(FromSizes):
    """Sizes of one ``bench serve`` run.

    Attributes:
        methods: Methods to bench (None: ``no_demo`` and ``seetraceact``).
        size: Backbone size preset.
        num_steps: Action-expert Euler steps K per chunk.
        clients: Concurrent clients of the throughput phase.
        requests: Requests per client per throughput round.
        calls: Chunks per variant per latency round.
        warmup: Untimed rounds of each phase (three times as many for the first method).
        iters: Timed rounds of each phase.
        max_batch: The server's most requests per forward pass (``dcvla serve --max-batch``).
        batch_timeout_ms: The server's wait for more requests (``dcvla serve --batch-timeout-ms``).
        device: ``cpu`` or ``cuda``.
        quick: Tiny dataset instead of the mp4 one.
    """

    methods: tuple[str, ...] | None = None
    size: str = "small"
    num_steps: int = 4
    clients: int = 4
    requests: int = 8
    calls: int = 4
    warmup: int = 2
    iters: int = 5
    max_batch: int = 8
    batch_timeout_ms: float = 5.0
    device: str = "cpu"
    quick: bool = False

    # --quick: tiny backbone, 2 clients x 3 requests, 1 warm-up + 3 timed rounds
    QUICK_SIZES: ClassVar[dict[str, Any]] = {
        "size": "tiny",
        "clients": 2,
        "requests": 3,
        "calls": 2,
        "warmup": 1,
        "iters": 3,
    }


@dataclass
class ServeRequest:
    """What every bench request sends, as a robot client would.

    Attributes:
        prompt: The instruction.
        cameras: Camera keys in training order (V of them).
        images: ``(V, H, W, 3)`` uint8 views.
        state: ``(S,)`` float32 raw state.
        demo: ``(T, h, w, 3)`` uint8 demo video for the reset (None: the method uses none).
        episode_length: Expected episode length sent with the reset (None: not sent).
    """

    prompt: str
    cameras: tuple[str, ...]
    images: np.ndarray
    state: np.ndarray
    demo: np.ndarray | None
    episode_length: int | None

    def views(self, batch: int = 1) -> np.ndarray:
        """``(batch, V, 3, H, W)`` uint8: the views as :meth:`BatchedPolicy.predict` takes them."""
        return np.repeat(self.images.transpose(0, 3, 1, 2)[None], batch, axis=0)

    def states(self, batch: int = 1) -> np.ndarray:
        """``(batch, S)`` float32."""
        return np.repeat(self.state[None], batch, axis=0)

    def step_message(self) -> dict[str, Any]:
        """The step request of the wire protocol (``executed`` 0: every chunk is planned for step 0)."""
        images = dict(zip(self.cameras, self.images, strict=True))
        return {"images": images, "state": self.state, "executed": 0}

    def save(self, path: Path) -> Path:
        """Write the ``.npz`` that :mod:`framework.perf.openpi_client_loop` reads."""
        arrays: dict[str, np.ndarray] = {
            "prompt": np.array(self.prompt),
            "cameras": np.array(self.cameras),
            "images": self.images,
            "state": self.state,
        }
        if self.demo is not None:
            arrays["demo"] = self.demo
        if self.episode_length is not None:
            arrays["episode_length"] = np.array(self.episode_length)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **arrays)
        return path


def bench_request(subject: Subject) -> ServeRequest:
    """The first sample of ``subject``'s batch as a client request (state zeros, as ``bench infer``)."""
    frames, length = demo_input(subject)
    demo = None if frames is None else frames.permute(0, 2, 3, 1).contiguous().numpy()
    images = subject.batch["images"][0].permute(0, 2, 3, 1).contiguous().cpu().numpy()
    return ServeRequest(
        prompt=subject.batch["instruction"][0],
        cameras=tuple(subject.data.cameras),
        images=images,
        state=np.zeros(subject.data.state_dim, dtype=np.float32),
        demo=demo,
        episode_length=length,
    )


def save_run(subject: Subject, run_dir: Path) -> Path:
    """Write ``subject``'s policy as a run that ``dcvla serve`` loads; returns the checkpoint directory.

    ``config.yaml`` is the resolved config and the checkpoint (step 0) carries the metadata that training
    writes (``framework.training.loop``: run name, normalizer, dataset facts).
    """
    from framework.config.loader import dump_config
    from framework.core.atomic import atomic_write_text
    from framework.rundir.checkpoint import save_checkpoint

    atomic_write_text(run_dir / "config.yaml", dump_config(subject.config))
    meta = {"run": subject.config.name, "normalizer": subject.data.normalizer.to_dict()}
    meta.update(subject.data.describe())
    return save_checkpoint(run_dir, 0, subject.policy.state_dict(), {}, meta, keep=1)


@contextlib.contextmanager
def _quiet_server_logs() -> Iterator[None]:
    """The server's and websockets' per-connection INFO lines off (as ``dcvla serve`` without -v)."""
    loggers = [logging.getLogger(name) for name in QUIET_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(max(lg.getEffectiveLevel(), logging.WARNING))
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def _start(policy: BatchedPolicy, spec: ServingSpec, request: ServeRequest) -> EpisodeSession:
    """An in-process episode started as the server starts a reset's (demo sampled by the same code)."""
    frames = None if request.demo is None else spec.demo_processor.from_video(request.demo)
    return policy.start(request.prompt, frames, episode_length=request.episode_length, seed=0)


def _timed(fn: Callable[[], object], calls: int) -> list[float]:
    """Seconds of each of ``calls`` calls of ``fn``."""
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def on_model_thread(
    server: PolicyServer, fns: dict[str, Callable[[], object]]
) -> dict[str, Callable[[], object]]:
    """``fns`` run on the server's model thread, where its own steps run.

    The whole bench keeps torch on that one thread: a second thread in torch slows both on CPU
    (:mod:`framework.serving.model_thread`).
    """
    run = server.batcher.model_thread.run
    return {name: partial(run, fn) for name, fn in fns.items()}


def in_process_calls(
    policy: BatchedPolicy, spec: ServingSpec, request: ServeRequest
) -> dict[str, Callable[[], object]]:
    """One chunk in process: ``in_process`` (predict) and ``in_process_codec`` (bytes in, bytes out).

    ``in_process_codec`` is the server's work for a step without the network, the event loop and the
    batcher: decode the msgpack request, validate it (:func:`framework.serving.requests.parse_request`),
    predict, encode the reply. The bench runs both on the server's model thread (:func:`on_model_thread`).
    """
    from framework.serving.codec import packb, unpackb
    from framework.serving.requests import StepRequest, parse_request

    session = _start(policy, spec, request)
    views, states = request.views(), request.states()
    message = packb(request.step_message())

    def in_process() -> None:
        policy.predict([session], views, states, [0])

    def in_process_codec() -> None:
        parsed = parse_request(unpackb(message), spec)
        assert isinstance(parsed, StepRequest)
        obs = parsed.observation
        actions = policy.predict([session], obs.images[None], obs.state[None], [obs.executed])
        packb({"actions": actions[0], "step": 0, "server_timing": {}})

    return {"in_process": in_process, "in_process_codec": in_process_codec}


def _stats(seconds: list[float]) -> dict[str, float | int]:
    return {
        "median_ms": 1e3 * statistics.median(seconds),
        "p90_ms": 1e3 * percentile(seconds, 90),
        "n": len(seconds),
    }


def _timed_bursts(client: OpenpiClient, warmup: int) -> list[dict[str, Any]]:
    """The client's replies of the timed rounds (one burst per round, warm-up ones dropped)."""
    return client.bursts[warmup:]


def latency_phase(
    server: PolicyServer,
    request: ServeRequest,
    client: OpenpiClient,
    cfg: ServeBenchConfig,
    warmup: int,
) -> dict[str, Any]:
    """Per round ``calls`` chunks in process, ``calls`` through the codec, ``calls`` client round trips."""
    calls = server.batcher.model_thread.run(in_process_calls, server.policy, server.spec, request)
    local = on_model_thread(server, calls)
    calls: dict[str, Callable[[], list[float]]] = {
        k: partial(_timed, fn, cfg.calls) for k, fn in local.items()
    }
    calls["client"] = partial(client.run, cfg.calls)
    samples = interleaved_rounds(calls, cfg.iters, warmup)
    stats = {name: _stats(values) for name, values in samples.items()}
    server_ms = [ms for burst in _timed_bursts(client, warmup) for ms in burst["server_ms"]]
    client_ms, local_ms = stats["client"]["median_ms"], stats["in_process"]["median_ms"]
    return {
        **stats,
        "server_total_ms": statistics.median(server_ms),
        "overhead_ms": client_ms - local_ms,
        "client_over_in_process": ratio(client_ms, local_ms),
    }


def throughput_phase(
    server: PolicyServer,
    request: ServeRequest,
    clients: list[OpenpiClient],
    cfg: ServeBenchConfig,
    warmup: int,
) -> dict[str, Any]:
    """Requests/s of ``clients x requests`` chunks: sequential and batched in process, through the server."""
    policy, spec, n = server.policy, server.spec, len(clients)
    run = server.batcher.model_thread.run
    one = run(_start, policy, spec, request)
    sessions = [run(_start, policy, spec, request) for _ in range(n)]
    views, states, views_n, states_n = request.views(), request.states(), request.views(n), request.states(n)

    def sequential() -> None:
        for _ in range(n * cfg.requests):
            policy.predict([one], views, states, [0])

    def batched() -> None:
        for _ in range(cfg.requests):
            policy.predict(sessions, views_n, states_n, [0] * n)

    def served() -> None:
        for client in clients:
            client.send(cfg.requests)
        for client in clients:
            client.receive()

    before = Counter(server.batcher.batch_sizes)
    local = on_model_thread(server, {"in_process_sequential": sequential, "in_process_batched": batched})
    variants = {**local, "server": served}
    seconds = interleaved_times(variants, cfg.iters, warmup, cfg.device)
    passes = Counter(server.batcher.batch_sizes) - before
    rps = {f"{name}_rps": n * cfg.requests / s for name, s in seconds.items()}
    loaded = [t for client in clients for burst in _timed_bursts(client, warmup) for t in burst["times_s"]]
    return {
        **rps,
        "server_over_sequential": ratio(rps["server_rps"], rps["in_process_sequential_rps"]),
        "server_over_batched": ratio(rps["server_rps"], rps["in_process_batched_rps"]),
        "batch_sizes": {str(k): v for k, v in sorted(passes.items())},
        "mean_batch_size": sum(k * v for k, v in passes.items()) / max(1, passes.total()),
        "latency_under_load": _stats(loaded),
    }


def _replies(clients: list[OpenpiClient]) -> dict[str, Any]:
    """What every client reply looked like: distinct action shapes and dtypes, all finite."""
    bursts = [burst for client in clients for burst in client.bursts]
    shapes = sorted({tuple(shape) for burst in bursts for shape in burst["shapes"]})
    return {
        "client_action_shapes": [list(s) for s in shapes],
        "client_action_dtypes": sorted({d for burst in bursts for d in burst["dtypes"]}),
        "client_actions_finite": all(burst["finite"] for burst in bursts),
        "client_replies": sum(len(burst["times_s"]) for burst in bursts),
    }


def _check_replies(replies: dict[str, Any], expected: list[int]) -> None:
    """Raise unless every client reply held ``expected`` ``(H, A)`` finite float32 actions."""
    if (
        replies["client_action_shapes"] != [expected]
        or replies["client_action_dtypes"] != ["float32"]
        or not replies["client_actions_finite"]
    ):
        raise RuntimeError(
            f"openpi client replies: expected finite float32 actions {expected}, got {replies}"
        )


def _wait_disconnected(server: PolicyServer, timeout_s: float = 30) -> None:
    """Wait until no connection is open (an idle open episode would hold the next phase's batches)."""
    deadline = time.monotonic() + timeout_s
    while server.connections:
        if time.monotonic() > deadline:
            raise RuntimeError(f"{server.connections} client connection(s) still open after {timeout_s} s")
        time.sleep(0.02)


def prepare(name: str, cfg: ServeBenchConfig, work: Path) -> tuple[BatchedPolicy, ServingSpec, ServeRequest]:
    """Method ``name``'s policy built as ``bench infer`` builds it, saved, and loaded as ``dcvla serve`` does.

    Returns:
        ``(policy, spec, request)``: the loaded :class:`BatchedPolicy`, its serving contract and the
        request every client sends.
    """
    from framework.serving.load import load_policy

    backbone = {"size": cfg.size, "tune_llm": True, "num_inference_steps": cfg.num_steps}
    data = QUICK_DATA if cfg.quick else FULL_DATA
    raw = experiment(work, method_section(name, cfg.size), backbone, data, 1, num_workers=0)
    subject = build_subject(raw, 1, cfg.device)
    request = bench_request(subject)
    run_dir = work / f"serve_run_{name}_{cfg.size}"
    save_run(subject, run_dir)
    del subject
    gc.collect()
    policy, spec = load_policy(run_dir, cfg.device, seed=0, max_batch=cfg.max_batch)
    return policy, spec, request


def bench_method(
    name: str, cfg: ServeBenchConfig, work: Path, python: Path, warmup: int, model: ModelThread
) -> tuple[dict[str, Any], str]:
    """Serve method ``name`` and time both phases; returns ``(figures, the clients' numpy version)``.

    Everything torch runs on ``model`` (build, save, load, in-process calls, the server's own work).
    """
    from framework.serving.server import PolicyServer, ServerThread

    policy, spec, request = model.run(prepare, name, cfg, work)
    npz = request.save(work / f"serve_request_{name}.npz")
    logs = work / f"serve_logs_{name}"
    logs.mkdir(parents=True, exist_ok=True)
    server = PolicyServer(policy, spec, cfg.max_batch, cfg.batch_timeout_ms, model_thread=model)
    with ServerThread(server) as thread:
        with open_clients(python, thread.port, npz, [logs / "latency.log"]) as every:
            latency = latency_phase(server, request, every[0], cfg, warmup)
        _wait_disconnected(server)
        names = [logs / f"throughput_{i}.log" for i in range(cfg.clients)]
        with open_clients(python, thread.port, npz, names) as clients:
            throughput = throughput_phase(server, request, clients, cfg, warmup)
    replies = _replies(every + clients)
    expected = [spec.action_horizon, spec.action_dim]
    _check_replies(replies, expected)
    figures = {"action_shape": expected, **replies, "latency": latency, "throughput": throughput}
    return figures, str(every[0].wait_ready()["numpy"])


def run_serve_bench(cfg: ServeBenchConfig, work_dir: Path) -> dict[str, Any]:
    """Bench every method of ``cfg``; returns the JSON payload."""
    from framework.serving.openpi_env import OPENPI_CLIENT

    python = client_python()
    names = baseline_first(cfg.methods, DEFAULT_METHODS)
    methods: dict[str, Any] = {}
    client: dict[str, Any] = {}
    model = ModelThread("dcvla-bench-model")
    try:
        with _quiet_server_logs():
            for i, name in enumerate(names):
                warmup = cfg.warmup * 3 if i == 0 else cfg.warmup  # the process's first calls pay set-up
                methods[name], numpy_version = bench_method(name, cfg, work_dir, python, warmup, model)
                client = {"package": OPENPI_CLIENT, "python": str(python), "numpy": numpy_version}
                model.run(gc.collect)
    finally:
        model.shutdown()
    return {
        "bench": "serve",
        "config": {**cfg.__dict__, "methods": names},
        "client": client,
        "methods": methods,
        "targets": TARGETS,
    }


def _latency_row(name: str, lat: dict[str, Any]) -> list[Any]:
    client = f"{fmt(lat['client']['median_ms'])} / {fmt(lat['client']['p90_ms'])}"
    local = [lat[k]["median_ms"] for k in ("in_process", "in_process_codec")]
    return [name, *local, client, lat["overhead_ms"], lat["client_over_in_process"]]


def _throughput_row(name: str, tp: dict[str, Any]) -> list[Any]:
    keys = ("in_process_sequential_rps", "in_process_batched_rps", "server_rps", "server_over_sequential")
    return [name, *(tp[k] for k in keys), tp["server_over_batched"], tp["mean_batch_size"]]


def print_serve(payload: dict[str, Any]) -> None:
    """The serve bench's two tables: latency, then throughput."""
    cfg, methods = payload["config"], payload["methods"]
    print_table(
        f"bench serve: one chunk (VLM + {cfg['num_steps']} expert steps), size {cfg['size']}, "
        f"{cfg['device']}: ms, medians (client: median / p90)",
        ["method", "in-process", "+ codec", "client", "overhead", "client / in-proc"],
        [_latency_row(name, r["latency"]) for name, r in methods.items()],
    )
    print_table(
        f"bench serve: {cfg['clients']} clients x {cfg['requests']} requests, requests/s",
        ["method", "sequential", "batched", "server", "/ seq", "/ batched", "batch"],
        [_throughput_row(name, r["throughput"]) for name, r in methods.items()],
    )
