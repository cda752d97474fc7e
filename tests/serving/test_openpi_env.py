"""The cached openpi-client venv: built once even when several test workers ask for it at once."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from framework.serving import openpi_env


def test_concurrent_first_uses_build_the_venv_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    builds: list[Path] = []

    def slow_build(venv: Path, timeout_s: float) -> None:  # stands in for venv + pip install
        builds.append(venv)
        time.sleep(0.3)
        python = openpi_env._python(venv)
        python.parent.mkdir(parents=True)
        python.write_text("")
        (venv / openpi_env._READY).write_text("\n".join(openpi_env.REQUIREMENTS) + "\n")

    monkeypatch.setattr(openpi_env, "_build", slow_build)
    venv = tmp_path / "openpi-client-venv"
    with ThreadPoolExecutor(4) as pool:
        pythons = set(pool.map(lambda _: openpi_env.openpi_client_python(venv), range(4)))
    assert builds == [venv] and pythons == {openpi_env._python(venv)}
    assert openpi_env.openpi_client_python(venv) == openpi_env._python(venv) and len(builds) == 1


def test_a_stale_marker_rebuilds(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    venv = tmp_path / "venv"
    python = openpi_env._python(venv)
    python.parent.mkdir(parents=True)
    python.write_text("")
    (venv / openpi_env._READY).write_text("openpi-client==0.0.1\n")  # other requirements
    builds: list[Path] = []
    monkeypatch.setattr(openpi_env, "_build", lambda v, t: builds.append(v))
    openpi_env.openpi_client_python(venv)
    assert builds == [venv]
