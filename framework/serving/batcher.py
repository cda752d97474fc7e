"""Micro-batching of step requests: one :meth:`BatchedPolicy.predict` for the requests pending together.

All model work (steps and episode starts) runs on one worker thread, so the asyncio event loop keeps
serving websocket traffic (pings, new connections, validation) while a forward pass runs, and the
policy never sees two calls at once.
"""

from __future__ import annotations

import asyncio
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from framework.inference import BatchedPolicy, EpisodeSession
from framework.serving.model_thread import ModelThread

T = TypeVar("T")


@dataclass
class StepResult:
    """One session's chunk and how it was computed.

    Attributes:
        actions: ``(H, A)`` float32 actions.
        step: Episode step ``t`` of the observation the chunk was planned for.
        infer_ms: Wall time of the forward pass that computed it.
        queue_ms: Time the request waited for its batch to start.
        batch_size: Requests answered by that forward pass.
    """

    actions: np.ndarray
    step: int
    infer_ms: float
    queue_ms: float
    batch_size: int


@dataclass
class _Pending:
    session: EpisodeSession
    images: np.ndarray  # (V, 3, H, W) uint8
    state: np.ndarray  # (S,) float32
    executed: int | None
    future: asyncio.Future
    queued: float = field(default_factory=time.perf_counter)


class StepBatcher:
    """Gathers pending step requests into batches and runs them on the model thread.

    A batch starts with the first pending request and takes whatever else arrives within
    ``timeout_s`` (or until ``max_batch``); while it runs, new requests queue for the next one.

    Args:
        policy: The policy; used only from the model thread.
        max_batch: Most requests per forward pass.
        timeout_s: Longest wait for more requests after the first one of a batch.
        model_thread: The thread that loaded the policy (:mod:`framework.serving.model_thread`; None: a
            new one, ended by :meth:`stop`).
    """

    def __init__(
        self,
        policy: BatchedPolicy,
        max_batch: int = 8,
        timeout_s: float = 0.005,
        model_thread: ModelThread | None = None,
    ) -> None:
        if max_batch < 1:
            raise ValueError(f"max_batch must be >= 1, got {max_batch}")
        if timeout_s < 0:
            raise ValueError(f"timeout_s must be >= 0, got {timeout_s}")
        self.policy = policy
        self.max_batch = max_batch
        self.timeout_s = timeout_s
        self.batch_sizes: Counter[int] = Counter()  # forward passes by batch size
        # episodes that may send steps (kept current by the server): a batch holding that many requests
        # stops waiting, so a lone client never waits for the timeout (None: always wait)
        self.open_episodes: int | None = None
        self._owns_thread = model_thread is None
        self.model_thread = model_thread or ModelThread()
        self._queue: asyncio.Queue[_Pending] | None = None
        self._task: asyncio.Task | None = None

    @property
    def forward_passes(self) -> int:
        """``predict`` calls so far."""
        return sum(self.batch_sizes.values())

    def start(self) -> None:
        """Start the batching loop on the running event loop."""
        self._queue = asyncio.Queue()
        self._task = asyncio.get_running_loop().create_task(self._loop(), name="dcvla-step-batcher")

    async def stop(self) -> None:
        """Stop the loop, fail what is still pending and release the model thread."""
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
        while self._queue is not None and not self._queue.empty():
            pending = self._queue.get_nowait()
            if not pending.future.done():
                pending.future.set_exception(RuntimeError("the server is shutting down"))
        if self._owns_thread:
            self.model_thread.shutdown()

    async def call(self, fn: Callable[..., T], *args: Any) -> T:
        """Run ``fn(*args)`` on the model thread (e.g. :meth:`BatchedPolicy.start`)."""
        return await self.model_thread.call(fn, *args)

    async def predict(
        self, session: EpisodeSession, images: np.ndarray, state: np.ndarray, executed: int | None
    ) -> StepResult:
        """One chunk for ``session``, computed in a batch with other pending requests.

        Args:
            session: The episode (at most one pending request per session).
            images: ``(V, 3, H, W)`` uint8 views in training order.
            state: ``(S,)`` float32 raw state.
            executed: Actions the client executes before its next request (None: H).
        """
        if self._queue is None:
            raise RuntimeError("StepBatcher.start() was not called")
        future = asyncio.get_running_loop().create_future()
        await self._queue.put(_Pending(session, images, state, executed, future))
        return await future

    async def _gather(self) -> list[_Pending]:
        assert self._queue is not None
        batch = [await self._queue.get()]
        deadline = time.perf_counter() + self.timeout_s
        while len(batch) < min(self.max_batch, self.open_episodes or self.max_batch):
            if not self._queue.empty():
                batch.append(self._queue.get_nowait())
                continue
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                break
            try:
                batch.append(await asyncio.wait_for(self._queue.get(), remaining))
            except TimeoutError:
                break
        return [p for p in batch if not p.future.done()]  # a cancelled request (client gone) drops out

    def _run(self, batch: list[_Pending]) -> tuple[np.ndarray, list[int], float, float]:
        started = time.perf_counter()
        steps = [p.session.step for p in batch]
        actions = self.policy.predict(
            [p.session for p in batch],
            np.stack([p.images for p in batch]),
            np.stack([p.state for p in batch]),
            [p.executed for p in batch],
        )
        return actions, steps, started, (time.perf_counter() - started) * 1000

    async def _loop(self) -> None:
        while True:
            batch = await self._gather()
            if not batch:
                continue
            try:
                actions, steps, started, infer_ms = await self.call(self._run, batch)
            except Exception as exc:  # answered to every request of the batch; the loop goes on
                for p in batch:
                    if not p.future.done():
                        p.future.set_exception(exc)
                continue
            self.batch_sizes[len(batch)] += 1
            for p, chunk, step in zip(batch, actions, steps, strict=True):
                if not p.future.done():
                    queue_ms = (started - p.queued) * 1000
                    p.future.set_result(StepResult(chunk, step, infer_ms, queue_ms, len(batch)))
