"""The model thread: the one thread of a server process that runs torch."""

from __future__ import annotations

import asyncio
import threading

import numpy as np
import pytest

from framework.serving.batcher import StepBatcher
from framework.serving.model_thread import ModelThread


class _RecordingPolicy:
    """Stands in for a BatchedPolicy: records the thread each call runs on."""

    def __init__(self) -> None:
        self.threads: list[str] = []

    def predict(self, sessions, images, states, executed):
        self.threads.append(threading.current_thread().name)
        return np.zeros((len(sessions), 2, 1), dtype=np.float32)


class _Session:
    step = 0


def test_run_and_call_use_one_named_thread() -> None:
    model = ModelThread("dcvla-test-model")
    try:
        first = model.run(lambda: threading.current_thread())
        second = asyncio.run(model.call(lambda: threading.current_thread()))
        assert first is second and first.name.startswith("dcvla-test-model")
        assert first is not threading.main_thread()
        with pytest.raises(ZeroDivisionError):  # errors reach the caller
            model.run(lambda: 1 / 0)
    finally:
        model.shutdown()


def test_batcher_runs_steps_on_the_given_thread_and_leaves_it_running() -> None:
    model = ModelThread("dcvla-loaded-here")
    loaded_on = model.run(lambda: threading.current_thread().name)
    policy = _RecordingPolicy()

    async def serve_one() -> None:
        batcher = StepBatcher(policy, model_thread=model)  # type: ignore[arg-type]
        batcher.start()
        result = await batcher.predict(
            _Session(), np.zeros((1, 3, 2, 2), np.uint8), np.zeros(1, np.float32), 0
        )
        assert result.actions.shape == (2, 1)
        await batcher.stop()

    try:
        asyncio.run(serve_one())
        assert policy.threads == [loaded_on]  # the step ran where the policy was loaded
        assert model.run(lambda: 7) == 7  # a thread the batcher did not create outlives it
    finally:
        model.shutdown()


def test_batcher_without_a_thread_ends_its_own() -> None:
    async def start_and_stop() -> ModelThread:
        batcher = StepBatcher(_RecordingPolicy())  # type: ignore[arg-type]
        batcher.start()
        await batcher.stop()
        return batcher.model_thread

    own = asyncio.run(start_and_stop())
    with pytest.raises(RuntimeError):  # shut down: no new work
        own.run(lambda: None)
