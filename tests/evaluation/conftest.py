"""A tiny generated tabletop benchmark and two tiny runs trained on it, built once per session."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.evaluation.helpers import generate_benchmark, train_tiny_run

EVAL = {"max_steps": 4, "executed_steps": 3}  # short episodes: two chunks, the second cut to 1 action


@pytest.fixture(scope="session")
def tabletop_bench(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``press_button``: one training pair, two evaluation seeds, 32 px, h264 (about a minute)."""
    pytest.importorskip("robosuite")
    return generate_benchmark(tmp_path_factory.mktemp("tabletop") / "bench")


@pytest.fixture(scope="session")
def no_demo_run(tabletop_bench: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ``no_demo`` run trained for 2 steps (tiny backbone); its eval: block sets 6-step episodes."""
    return train_tiny_run(
        tabletop_bench, tmp_path_factory.mktemp("runs") / "no_demo", {"type": "no_demo"}, **EVAL
    )


@pytest.fixture(scope="session")
def sta_run(tabletop_bench: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny SeeTraceAct run (2-D traces on front and side) trained for 2 steps."""
    from methods.seetraceact.config import SeeTraceActConfig

    method = {"type": "seetraceact", **SeeTraceActConfig.tiny_overrides}
    return train_tiny_run(tabletop_bench, tmp_path_factory.mktemp("runs") / "sta", method, **EVAL)


def copy_run(run: Path, to: Path) -> Path:
    """A copy of a trained run directory without its evaluation (each test evaluates its own)."""
    shutil.copytree(run, to, ignore=shutil.ignore_patterns("eval"))
    return to
