"""Acceptance: openpi-client's WebsocketClientPolicy drives ``dcvla serve`` (the real CLI) unchanged."""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from framework.serving.openpi_env import NoNetworkError, openpi_client_python
from tests.helpers import REPO

CHECK = Path(__file__).with_name("openpi_client_check.py")


def _lines(stream, out: queue.Queue) -> None:
    for line in stream:
        out.put(line)
    out.put(None)


def _wait_for_url(lines: queue.Queue, timeout_s: float) -> tuple[str, int]:
    """``(host, port)`` from the server's ``serving ... on ws://HOST:PORT`` line."""
    deadline, seen = time.monotonic() + timeout_s, []
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=max(deadline - time.monotonic(), 0.01))
        except queue.Empty:
            break
        if line is None:
            break
        seen.append(line)
        found = re.search(r" on ws://([^:\s]+):(\d+)", line)
        if found:
            return found.group(1), int(found.group(2))
    raise AssertionError("dcvla serve did not report its address:\n" + "".join(seen))


def test_openpi_websocket_client_policy_drives_dcvla_serve(demo_run: Path) -> None:
    try:
        python = openpi_client_python()
    except NoNetworkError as exc:
        pytest.skip(f"openpi-client could not be installed (no network): {exc}")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    server = subprocess.Popen(
        [sys.executable, "-m", "framework.cli", "serve", str(demo_run), "--port", "0", "--device", "cpu"],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_lines, args=(server.stdout, lines), daemon=True).start()
    try:
        host, port = _wait_for_url(lines, timeout_s=120)
        done = subprocess.run(
            [str(python), str(CHECK), host, str(port)], capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 0, f"openpi client check failed:\n{done.stdout}\n{done.stderr}"
        report = json.loads(done.stdout.strip().splitlines()[-1])
    finally:
        server.send_signal(signal.SIGTERM)
        code = server.wait(timeout=60)
    assert code == 0  # SIGTERM stops the server cleanly
    assert report["numpy"].startswith("1.")  # the client really ran in openpi-client's numpy<2 world
    assert report["metadata"]["action_horizon"] == 16 and report["metadata"]["needs_demo"]
    assert report["reset"]["demo_frames"] == 4
    assert report["first"] == {"shape": [16, 7], "dtype": "float32", "step": 0}
    assert report["error"].startswith("Error in inference server:\ninvalid request: state:")
    assert report["second"] == {"shape": [16, 7], "step": 8}
