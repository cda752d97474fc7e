"""Fixtures of the experiment-file tests: test-only registries and a helper that writes YAML files."""

from __future__ import annotations

import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import pytest
from pydantic import Field

from framework.core.config import RegisteredConfig
from framework.core.registry import Registry


class _TestMethodConfig(RegisteredConfig):
    type: Literal["_test_method"] = "_test_method"
    n_tokens: int = Field(4, ge=0)  # query tokens
    weight: float = 0.1  # auxiliary-loss weight
    use_head: bool = True  # ablation switch
    layers: list[int] = Field(default_factory=lambda: [1, 2])  # layer indices


class _OtherMethodConfig(RegisteredConfig):
    type: Literal["_test_other"] = "_test_other"
    scale: float = 1.0


class _TestBackboneConfig(RegisteredConfig):
    type: Literal["_test_backbone"] = "_test_backbone"
    hidden: int = 8


MINIMAL = """\
name: exp
backbone: {type: _test_backbone}
method: {type: _test_method}
data: {dataset: data/robot}
train: {steps: 10, warmup_steps: 0}
"""


@pytest.fixture(scope="session")
def registries() -> dict[str, Registry[type]]:
    """Keyword arguments ``methods=``/``backbones=`` holding only the test configs."""
    methods: Registry[type] = Registry("method")
    methods.add("_test_method", _TestMethodConfig)
    methods.add("_test_other", _OtherMethodConfig)
    backbones: Registry[type] = Registry("backbone")
    backbones.add("_test_backbone", _TestBackboneConfig)
    return {"methods": methods, "backbones": backbones}


@pytest.fixture
def minimal() -> str:
    """A valid experiment file (no grid, no base)."""
    return MINIMAL


@pytest.fixture
def write(tmp_path: Path) -> Callable[[str, str], Path]:
    """Write dedented ``text`` to ``tmp_path / relative`` and return the path."""

    def _write(relative: str, text: str) -> Path:
        path = tmp_path / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text), encoding="utf-8")
        return path

    return _write
