"""A subprocess driven over pipes, one line per message: what the benches' worker processes share.

``dcvla bench serve``'s openpi clients (:mod:`framework.perf.openpi_clients`) and ``dcvla bench peer``'s
workers (:mod:`framework.perf.peer`) each start a process in another environment, write it one line per
request, read JSON lines back (on a reader thread, so a wait can time out) and quote the end of its
stderr log when it fails.
"""

from __future__ import annotations

import contextlib
import json
import queue
import subprocess
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

LOG_TAIL_CHARS = 3000  # how much of a failed process's stderr log an error quotes


class LineProcess:
    """A subprocess with piped stdin/stdout (text lines) and its stderr in a log file.

    Args:
        argv: Its command line.
        env: Its environment.
        log: File for its stderr.
        name: Name of the reader thread.
        cwd: Its working directory (None: this one's).
    """

    def __init__(
        self, argv: Sequence[str], env: dict[str, str], log: Path, name: str, cwd: str | None = None
    ) -> None:
        self.log = log
        self._stderr = log.open("w")
        self._proc = subprocess.Popen(
            list(argv),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
            env=env,
            cwd=cwd,
        )
        self._lines: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, name=name, daemon=True).start()

    def _read(self) -> None:
        assert self._proc.stdout is not None
        for line in self._proc.stdout:
            self._lines.put(line)
        self._lines.put(None)

    def write(self, line: str) -> None:
        """Send one line (``line`` without its newline).

        Raises:
            OSError: The process's stdin is closed (it exited).
        """
        assert self._proc.stdin is not None
        self._proc.stdin.write(line + "\n")
        self._proc.stdin.flush()

    def receive(self, timeout_s: float) -> dict[str, Any]:
        """The next JSON line; ``{"error": ...}`` if the process exited or said nothing in ``timeout_s``."""
        try:
            line = self._lines.get(timeout=timeout_s)
        except queue.Empty:
            line = None
        return json.loads(line) if line else {"error": "no reply (the process exited or timed out)"}

    def log_tail(self) -> str:
        """The end of the stderr log, for an error message."""
        self._stderr.flush()
        return self.log.read_text(errors="replace")[-LOG_TAIL_CHARS:]

    def close(self, quit_line: str, timeout_s: float = 30) -> None:
        """Send ``quit_line`` and close stdin; kill the process if it has not exited in ``timeout_s``."""
        with contextlib.suppress(OSError, ValueError):
            assert self._proc.stdin is not None
            self._proc.stdin.write(quit_line + "\n")
            self._proc.stdin.close()
        try:
            self._proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout_s)
        self._stderr.close()
