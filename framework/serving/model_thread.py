"""The one thread that runs torch in a server process.

On CPU, every thread that calls into torch gets its own OpenMP team. With two teams alive (e.g. the main
thread loaded the policy, the model thread runs it) there are more OpenMP threads than cores, libgomp
stops spin-waiting between parallel regions, and every op pays a sleep/wake-up: measured on the 2-core
development machine, one ``small`` chunk took 49 ms on the main thread alone, and 105-120 ms on either
thread once a second thread had run one (back to ~60 ms when that thread ended). So a server loads,
starts episodes and predicts on one :class:`ModelThread`, and nothing else in its process runs torch.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")


class ModelThread:
    """A single worker thread for all model work (load, episode starts, forward passes).

    Args:
        name: Thread name prefix (shown by ``py-spy`` and ``top -H``).
    """

    def __init__(self, name: str = "dcvla-policy") -> None:
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)

    def run(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """Run ``fn(*args, **kwargs)`` on the thread and wait for it (not from inside the event loop)."""
        return self._executor.submit(fn, *args, **kwargs).result()

    async def call(self, fn: Callable[..., T], *args: Any) -> T:
        """Await ``fn(*args)`` run on the thread (from the event loop)."""
        return await asyncio.get_running_loop().run_in_executor(self._executor, fn, *args)

    def shutdown(self) -> None:
        """Finish queued work and end the thread."""
        self._executor.shutdown(wait=True)
