"""The policy server: openpi's websocket policy protocol in front of a :class:`BatchedPolicy`.

Each connection gets the metadata right after it opens, then sends one msgpack request at a time and
gets one reply per request (see :mod:`framework.serving` for the protocol). Step requests of all
connections are batched by a :class:`~framework.serving.batcher.StepBatcher`.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from http import HTTPStatus
from typing import Any

from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from framework.inference import BatchedPolicy, EpisodeSession
from framework.serving.auth import AUTH_HEADER, AUTH_SCHEME, redacting_logger, refusal
from framework.serving.batcher import StepBatcher, StepResult
from framework.serving.codec import CodecError, packb, unpackb
from framework.serving.model_thread import ModelThread
from framework.serving.requests import Observation, ResetRequest, parse_request
from framework.serving.spec import DEFAULT_MAX_MESSAGE_MB, ProtocolError, ServingSpec

log = logging.getLogger(__name__)

HEALTH_PATH = "/healthz"


@dataclass
class _Connection:
    """One client's state: its current episode and how many it started."""

    session: EpisodeSession | None = None
    episodes: int = 0


def _ms(since: float) -> float:
    return round((time.perf_counter() - since) * 1000, 3)


class PolicyServer:
    """Serves one policy to any number of websocket clients.

    Args:
        policy: The policy (used only from the model thread).
        spec: Its contract (sent as metadata; requests are validated against it).
        max_batch: Most step requests per forward pass.
        batch_timeout_ms: Longest wait for more requests once one is pending.
        max_message_mb: Largest accepted message (a demo video travels in one message).
        model_thread: The thread the policy was loaded on, which then runs all its work (None: a new
            one); see :mod:`framework.serving.model_thread` for why it matters on CPU.
        api_key: Key every websocket handshake must carry as ``Authorization: Api-Key <key>``
            (None: anyone may connect); see :mod:`framework.serving.auth`.
    """

    def __init__(
        self,
        policy: BatchedPolicy,
        spec: ServingSpec,
        max_batch: int = 8,
        batch_timeout_ms: float = 5.0,
        max_message_mb: float = DEFAULT_MAX_MESSAGE_MB,
        model_thread: ModelThread | None = None,
        api_key: str | None = None,
    ) -> None:
        self.policy = policy
        self.spec = spec
        self.batcher = StepBatcher(
            policy, max_batch=max_batch, timeout_s=batch_timeout_ms / 1000, model_thread=model_thread
        )
        self.max_message_bytes = int(max_message_mb * 2**20)
        self.connections = 0
        self._api_key = api_key  # kept out of logs and reprs
        self.refused = 0  # handshakes refused for a missing or wrong key

    async def serve(
        self, host: str, port: int, ready: Callable[[str, int], None] | None = None, stop: Any = None
    ) -> None:
        """Serve until ``stop`` (an awaitable) completes, or forever.

        Args:
            host: Interface to bind (``127.0.0.1``: this machine only; ``0.0.0.0``: every interface).
            port: TCP port (0: a free one).
            ready: Called with the bound host and port once the server listens.
            stop: Awaitable ending the server (None: run until cancelled).
        """
        self.batcher.start()
        try:
            async with serve(
                self._handle,
                host,
                port,
                compression=None,
                max_size=self.max_message_bytes,
                process_request=self._admit,
                logger=redacting_logger(),
            ) as server:
                bound = server.sockets[0].getsockname()
                log.info("serving %s on ws://%s:%d", self.spec.run, bound[0], bound[1])
                if ready is not None:
                    ready(bound[0], bound[1])
                await (stop if stop is not None else asyncio.Future())
        finally:
            await self.batcher.stop()

    def _count_episodes(self, change: int) -> None:
        """Connections with an episode: the most step requests worth waiting for in one batch."""
        self.batcher.open_episodes = (self.batcher.open_episodes or 0) + change

    def _admit(self, connection: ServerConnection, request: Request) -> Response | None:
        """The answer to a request before any websocket upgrade, or None to go on with the handshake.

        ``GET /healthz`` answers 200 OK (for load balancers and scripts; it needs no key and tells only
        that the server is up). With a key, a handshake without it is answered 401 and one with another
        key 403, so a refused client never gets the metadata.
        """
        if request.path == HEALTH_PATH:
            return connection.respond(HTTPStatus.OK, "OK\n")
        if self._api_key is None:
            return None
        refused = refusal(request.headers.get_all(AUTH_HEADER), self._api_key)
        if refused is None:
            return None
        status, reason = refused
        self.refused += 1
        log.warning("refused %s: HTTP %d, %s", connection.remote_address, status.value, reason)
        response = connection.respond(status, reason + "\n")
        if status == HTTPStatus.UNAUTHORIZED:
            response.headers["WWW-Authenticate"] = AUTH_SCHEME
        return response

    async def _handle(self, ws: ServerConnection) -> None:
        self.connections += 1
        peer = ws.remote_address
        log.info("client %s connected (%d open)", peer, self.connections)
        state = _Connection()
        try:
            await ws.send(packb(self.spec.metadata()))
            async for message in ws:
                await ws.send(await self._answer(message, state))
        except ConnectionClosed:
            pass
        finally:
            self.connections -= 1
            if state.session is not None:
                self._count_episodes(-1)
            log.info("client %s disconnected after %d episode(s)", peer, state.episodes)

    async def _answer(self, message: str | bytes, state: _Connection) -> bytes | str:
        """The reply to one message: packed bytes, or a plain error string (openpi clients raise on it)."""
        received = time.perf_counter()
        try:
            if isinstance(message, str):
                raise ProtocolError("", "expected a binary msgpack message, got a text message")
            request = parse_request(unpackb(message), self.spec)
            if isinstance(request, ResetRequest):
                reply = await self._reset(request, state)
            else:
                if state.session is None:
                    raise ProtocolError(
                        "reset", "no episode on this connection: send a request with 'reset': True first"
                    )
                reply = await self._step(state.session, request.observation)
        except (ProtocolError, CodecError) as exc:
            return f"invalid request: {exc}"
        except Exception as exc:
            log.exception("request failed")
            return f"server error: {type(exc).__name__}: {exc}"
        reply["server_timing"]["total_ms"] = _ms(received)
        return packb(reply)

    def _start(self, request: ResetRequest) -> tuple[EpisodeSession, int]:
        """Sample the demo as training did and start the episode (model thread)."""
        frames = None if request.demo is None else self.spec.demo_processor.from_video(request.demo)
        session = self.policy.start(
            request.prompt, frames, episode_length=request.episode_length, seed=request.seed
        )
        return session, 0 if frames is None else len(frames)

    async def _reset(self, request: ResetRequest, state: _Connection) -> dict[str, Any]:
        started = time.perf_counter()
        session, demo_frames = await self.batcher.call(self._start, request)
        reset_ms = _ms(started)  # demo sampling and encoding (plus any forward pass it waited for)
        if state.session is None:
            self._count_episodes(+1)
        state.session, state.episodes = session, state.episodes + 1
        info = {
            "reset": True,
            "episode": state.episodes,
            "demo_frames": demo_frames,
            "demo_ignored": request.demo_ignored,
            "demo_camera": request.demo_camera,
        }
        if request.observation is None:
            return {**info, "step": 0, "server_timing": {"reset_ms": reset_ms}}
        reply = await self._step(session, request.observation)
        reply["server_timing"]["reset_ms"] = reset_ms
        return {**info, **reply}

    async def _step(self, session: EpisodeSession, obs: Observation) -> dict[str, Any]:
        result: StepResult = await self.batcher.predict(session, obs.images, obs.state, obs.executed)
        return {
            "actions": result.actions,
            "step": result.step,
            "server_timing": {
                "infer_ms": round(result.infer_ms, 3),
                "queue_ms": round(result.queue_ms, 3),
                "batch_size": result.batch_size,
            },
        }


class ServerThread:
    """A :class:`PolicyServer` on a background thread with its own event loop (tests, notebooks).

    Args:
        server: The server.
        host: Interface to bind.
        port: TCP port (0: a free one; read :attr:`port` after :meth:`start`).
    """

    def __init__(self, server: PolicyServer, host: str = "127.0.0.1", port: int = 0) -> None:
        self.server, self.host, self.port = server, host, port
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Future | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        """``ws://host:port``."""
        return f"ws://{self.host}:{self.port}"

    def start(self, timeout_s: float = 30) -> ServerThread:
        """Start serving (once; a started server is returned as is); returns once the server listens."""
        if self._thread is not None:
            return self
        self._thread = threading.Thread(target=self._main, name="dcvla-serve", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise RuntimeError(f"the policy server did not start within {timeout_s} s")
        if self._error is not None:
            raise RuntimeError(f"the policy server failed to start: {self._error!r}") from self._error
        return self

    def _main(self) -> None:
        async def main() -> None:
            self._loop = asyncio.get_running_loop()
            self._stop = self._loop.create_future()
            await self.server.serve(self.host, self.port, ready=self._on_ready, stop=self._stop)

        try:
            asyncio.run(main())
        except BaseException as exc:  # reported by start() when it happens before the server listens
            self._error = exc
            self._ready.set()

    def _on_ready(self, host: str, port: int) -> None:
        self.port = port
        self._ready.set()

    def stop(self, timeout_s: float = 30) -> None:
        """Stop serving and join the thread."""
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(lambda: self._stop.done() or self._stop.set_result(None))
        if self._thread is not None:
            self._thread.join(timeout_s)

    def __enter__(self) -> ServerThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
