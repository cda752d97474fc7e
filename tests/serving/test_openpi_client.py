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


def _client_python() -> Path:
    try:
        return openpi_client_python()
    except NoNetworkError as exc:
        pytest.skip(f"openpi-client could not be installed (no network): {exc}")


def _start_server(run: Path, *options: str) -> tuple[subprocess.Popen, queue.Queue, tuple[str, int]]:
    """``dcvla serve RUN --port 0 --device cpu OPTIONS`` (no DCVLA_API_KEY); its lines and address."""
    env = {k: v for k, v in os.environ.items() if k != "DCVLA_API_KEY"}
    env["PYTHONPATH"] = str(REPO)
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "framework.cli",
            "serve",
            str(run),
            "--port",
            "0",
            "--device",
            "cpu",
            *options,
        ],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_lines, args=(server.stdout, lines), daemon=True).start()
    try:
        return server, lines, _wait_for_url(lines, timeout_s=600)  # a loaded 2-core machine took > 120 s
    except BaseException:
        server.kill()
        raise


def _stop(server: subprocess.Popen, lines: queue.Queue) -> tuple[int, str]:
    """SIGTERM the server; its exit code and everything it printed."""
    server.send_signal(signal.SIGTERM)
    code = server.wait(timeout=60)
    printed = []
    while (line := lines.get(timeout=10)) is not None:
        printed.append(line)
    return code, "".join(printed)


def _check(python: Path, host: str, port: int, *options: str) -> dict:
    """Run openpi_client_check.py; its JSON report (asserting it exited 0)."""
    done = subprocess.run(
        [str(python), str(CHECK), host, str(port), *options], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, f"openpi client check failed:\n{done.stdout}\n{done.stderr}"
    return json.loads(done.stdout.strip().splitlines()[-1])


def _assert_served(report: dict) -> None:
    """The report of a full episode: what the served tiny vid2robot run answers."""
    assert report["numpy"].startswith("1.")  # the client really ran in openpi-client's numpy<2 world
    assert report["metadata"]["action_horizon"] == 16 and report["metadata"]["needs_demo"]
    assert report["reset"]["demo_frames"] == 4
    assert report["first"] == {"shape": [16, 7], "dtype": "float32", "step": 0}
    assert report["error"].startswith("Error in inference server:\ninvalid request: state:")
    assert report["second"] == {"shape": [16, 7], "step": 8}


def test_openpi_websocket_client_policy_drives_dcvla_serve(demo_run: Path) -> None:
    python = _client_python()
    server, lines, (host, port) = _start_server(demo_run)
    try:
        report = _check(python, host, port)
    finally:
        code, _ = _stop(server, lines)
    assert code == 0  # SIGTERM stops the server cleanly
    _assert_served(report)


def test_openpi_client_needs_the_served_api_key(demo_run: Path) -> None:
    key = "k3y-for-the-openpi-test"
    python = _client_python()
    server, lines, (host, port) = _start_server(demo_run, "--api-key", key)
    try:
        missing = _check(python, host, port, "--expect-refused")
        wrong = _check(python, host, port, "--expect-refused", "--api-key", "not-" + key)
        report = _check(python, host, port, "--api-key", key)  # WebsocketClientPolicy(api_key=key)
    finally:
        code, printed = _stop(server, lines)
    assert code == 0
    assert missing["status"] == 401 and "Authorization: Api-Key <key>" in missing["body"]
    assert wrong == {"status": 403, "body": "wrong API key\n"}
    _assert_served(report)  # with the right key nothing else changes
    assert "refused" in printed and "HTTP 403" in printed  # the server logs each refusal...
    assert key not in printed  # ...and never the key
