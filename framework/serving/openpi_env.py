"""A separate Python environment with ``openpi-client`` (it pins numpy<2), made once and cached.

The openpi-client acceptance test (``tests/serving/test_openpi_client.py``) and ``dcvla bench serve`` run
the real ``openpi_client.websocket_client_policy.WebsocketClientPolicy`` in it, as a subprocess: it cannot
share the dcvla environment (numpy 2). Location: ``~/.cache/dcvla/openpi-client-venv``, or
``DCVLA_OPENPI_CLIENT_VENV``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlsplit

OPENPI_CLIENT = "openpi-client==0.1.2"
# openpi-client 0.1.2 imports typing_extensions (websocket_client_policy.py) without declaring it
REQUIREMENTS = (OPENPI_CLIENT, "typing_extensions>=4")
VENV = Path(os.environ.get("DCVLA_OPENPI_CLIENT_VENV", Path.home() / ".cache/dcvla/openpi-client-venv"))
_READY = ".dcvla-ready"  # written once the install succeeded (a half-made venv is rebuilt)


class NoNetworkError(RuntimeError):
    """``pip install openpi-client`` failed because the package index cannot be reached."""


def _python(venv: Path) -> Path:
    return venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def _looks_offline(log: str) -> bool:
    needles = (  # connection failures only: a package that is really missing must fail the test
        "NewConnectionError",
        "Max retries exceeded",
        "Network is unreachable",
        "Temporary failure in name resolution",
        "Failed to establish a new connection",
        "ConnectTimeout",
        "ReadTimeout",
        "ProxyError",
    )
    return any(n in log for n in needles)


def _index_reachable(timeout_s: float = 5) -> bool:
    """Whether a TCP connection to the package index (``PIP_INDEX_URL``, default PyPI) opens."""
    url = urlsplit(os.environ.get("PIP_INDEX_URL", "https://pypi.org/simple"))
    if url.scheme == "file":
        return True
    port = url.port or (443 if url.scheme == "https" else 80)
    try:
        socket.create_connection((url.hostname or "pypi.org", port), timeout=timeout_s).close()
    except OSError:
        return False
    return True


def openpi_client_python(venv: Path = VENV, timeout_s: float = 600) -> Path:
    """The python of a venv holding ``openpi-client`` (made with ``python -m venv`` + pip on first use).

    Raises:
        NoNetworkError: The install failed for lack of network (the caller skips).
        RuntimeError: Any other failure (with pip's output).
    """
    if _ready(venv):
        return _python(venv)
    with _exclusive(venv.parent / f".{venv.name}.lock"):  # parallel test workers build it once
        if not _ready(venv):
            _build(venv, timeout_s)
    return _python(venv)


def _ready(venv: Path) -> bool:
    marker = venv / _READY
    return marker.is_file() and marker.read_text().split() == list(REQUIREMENTS) and _python(venv).is_file()


@contextlib.contextmanager
def _exclusive(lock_path: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``lock_path`` (no lock where ``fcntl`` does not exist)."""
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "w") as handle:
        try:
            import fcntl
        except ImportError:  # not POSIX
            yield
            return
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _build(venv: Path, timeout_s: float) -> None:
    """Make the venv and install :data:`REQUIREMENTS` (the ready marker last)."""
    python = _python(venv)
    marker = venv / _READY
    shutil.rmtree(venv, ignore_errors=True)
    venv.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, capture_output=True, timeout=120)
    done = subprocess.run(
        [str(python), "-m", "pip", "install", "--quiet", *REQUIREMENTS],
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    if done.returncode != 0:
        log = done.stdout + done.stderr
        shutil.rmtree(venv, ignore_errors=True)
        if _looks_offline(log) or not _index_reachable():
            raise NoNetworkError(
                f"pip install {OPENPI_CLIENT} could not reach a package index:\n{log[-2000:]}"
            )
        raise RuntimeError(f"pip install {OPENPI_CLIENT} failed:\n{log[-4000:]}")
    marker.write_text("\n".join(REQUIREMENTS) + "\n")
