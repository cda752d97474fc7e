"""The clients of ``dcvla bench serve``: openpi-client processes driven over pipes.

Each :class:`OpenpiClient` is one :mod:`framework.perf.openpi_client_loop` subprocess of the
openpi-client venv (:mod:`framework.serving.openpi_env`): a real ``WebsocketClientPolicy`` with one
episode open, which times the step requests it is told to make and reports them as JSON lines.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from framework.core.errors import InvalidInputError
from framework.perf.line_process import LineProcess
from framework.serving.openpi_env import OPENPI_CLIENT, VENV, NoNetworkError, openpi_client_python

CLIENT_SCRIPT = Path(__file__).with_name("openpi_client_loop.py")
REPLY_TIMEOUT_S = 300.0  # longest wait for one client line (a burst of requests on a loaded machine)


def client_python() -> Path:
    """The python of the openpi-client venv, made on first use as the openpi-client test makes it.

    Raises:
        InvalidInputError: It cannot be made (no package index reachable, or pip failed).
    """
    try:
        return openpi_client_python()
    except (NoNetworkError, RuntimeError, OSError, subprocess.SubprocessError) as exc:
        raise InvalidInputError(
            f"dcvla bench serve runs {OPENPI_CLIENT} from its own venv ({VENV}; DCVLA_OPENPI_CLIENT_VENV "
            f"sets another) and could not make it: {exc}\nMake it once where a package index is "
            "reachable (PIP_INDEX_URL is honoured): python -c 'from framework.serving.openpi_env import "
            "openpi_client_python as f; print(f())'"
        ) from exc


class OpenpiClient:
    """One :mod:`framework.perf.openpi_client_loop` subprocess: a connected openpi-client with an episode.

    Args:
        python: The openpi-client venv's python.
        port: The server's localhost port.
        request: ``.npz`` of :meth:`ServeRequest.save`.
        log: File for the subprocess's stderr (quoted when it fails).

    Attributes:
        bursts: Every reply to :meth:`send` so far, in order.
    """

    def __init__(self, python: Path, port: int, request: Path, log: Path) -> None:
        self.log = log
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # nothing of the dcvla env
        argv = [str(python), str(CLIENT_SCRIPT), "127.0.0.1", str(port), str(request)]
        self._process = LineProcess(argv, env, log, "openpi-client-reader")
        self.ready: dict[str, Any] | None = None
        self.bursts: list[dict[str, Any]] = []

    def _receive(self) -> dict[str, Any]:
        message = self._process.receive(REPLY_TIMEOUT_S)
        if "error" in message:
            raise RuntimeError(
                f"openpi client failed: {message['error']}\n{self.log}:\n{self._process.log_tail()}"
            )
        return message

    def wait_ready(self) -> dict[str, Any]:
        """Wait for the connection and the reset; returns ``{"ready", "numpy", "metadata"}``."""
        if self.ready is None:
            self.ready = self._receive()
        return self.ready

    def send(self, n: int) -> None:
        """Start ``n`` step requests (answered by :meth:`receive`)."""
        self._process.write(str(n))

    def receive(self) -> dict[str, Any]:
        """The report of the requests last sent (``times_s``, ``server_ms``, ``batch_sizes``, ``shapes``)."""
        burst = self._receive()
        self.bursts.append(burst)
        return burst

    def run(self, n: int) -> list[float]:
        """``n`` step requests; their round-trip times in seconds."""
        self.send(n)
        return self.receive()["times_s"]

    def close(self, timeout_s: float = 30) -> None:
        """Ask the client to quit (killed if it does not), closing its connection."""
        self._process.close("quit", timeout_s)


@contextlib.contextmanager
def open_clients(python: Path, port: int, request: Path, logs: list[Path]) -> Iterator[list[OpenpiClient]]:
    """One client per log file, started together and ready (connected, episode reset); closed after."""
    clients: list[OpenpiClient] = []
    try:
        for log in logs:
            clients.append(OpenpiClient(python, port, request, log))
        for client in clients:
            client.wait_ready()
        yield clients
    finally:
        for client in clients:
            client.close()
