"""The import contract of pyproject.toml ([tool.importlinter]) holds, covers every module, and can fail."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from tests.helpers import REPO

LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")
_CONFIG = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"]
CONTRACTS = {contract["id"]: contract for contract in _CONFIG["contracts"]}
PACKAGES = ("framework", "backbones", "methods")


def _framework_modules() -> set[str]:
    """Every top-level module and package of framework/, read from the file tree."""
    names = {p.stem for p in (REPO / "framework").glob("*.py") if p.stem != "__init__"}
    names |= {p.name for p in (REPO / "framework").iterdir() if (p / "__init__.py").is_file()}
    return {f"framework.{n}" for n in names}


def _lint(root: Path, *contracts: str) -> subprocess.CompletedProcess[str]:
    only = [arg for contract in contracts for arg in ("--contract", contract)]
    return subprocess.run(
        [str(LINT_IMPORTS), "--config", str(root / "pyproject.toml"), "--no-cache", *only],
        cwd=root,
        env={"PYTHONPATH": str(root), "PATH": str(LINT_IMPORTS.parent)},
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_the_contract_holds_on_the_repository() -> None:
    result = _lint(REPO)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


def test_the_forbidden_lists_name_every_other_framework_module() -> None:
    """A new top-level module of framework/ must be placed in the contract, not slip past it."""
    others = _framework_modules() - {"framework.core"}
    assert set(CONTRACTS["core-floor"]["forbidden_modules"]) == others | {"backbones", "methods"}
    assert set(CONTRACTS["backbones"]["forbidden_modules"]) == others
    assert set(CONTRACTS["methods"]["forbidden_modules"]) == others - {"framework.data"}
    assert set(CONTRACTS["data"]["forbidden_modules"]) == others - {"framework.data"} | {
        "backbones",
        "methods",
    }
    assert set(CONTRACTS["benchmarks"]["forbidden_modules"]) == others - {
        "framework.data",
        "framework.benchmarks",
    } | {"backbones", "methods"}


@pytest.mark.parametrize(
    ("module", "upward", "contract"),
    [
        ("backbones/gr00t_n15/dims.py", "framework.training.loop", "backbones"),
        ("framework/core/errors.py", "framework.config.schema", "core-floor"),
        ("framework/data/stats.py", "framework.evaluation.records", "data"),
        ("methods/no_demo/method.py", "framework.policy", "methods"),
        ("backbones/video/config.py", "methods.seetraceact", "plugin-layers"),
        ("framework/benchmarks/tabletop/tasks.py", "framework.evaluation.records", "benchmarks"),
        ("framework/evaluation/stats.py", "framework.benchmarks.tabletop.tasks", "evaluation-generic"),
    ],
)
def test_a_deliberate_upward_import_breaks_the_contract(
    tmp_path: Path, module: str, upward: str, contract: str
) -> None:
    for package in PACKAGES:
        shutil.copytree(
            REPO / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__", "*.md")
        )
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / module
    target.write_text(target.read_text() + f"\n\ndef _late() -> None:\n    import {upward}  # noqa\n")
    result = _lint(tmp_path, contract)
    assert result.returncode != 0, result.stdout
    assert "1 broken" in result.stdout and upward in result.stdout


def test_no_import_cycle_between_packages() -> None:
    """Top-level packages of dcvla (framework.<x>, backbones, methods) import each other without a cycle,
    imports inside functions included (only `if TYPE_CHECKING:` imports are left out)."""
    import graphlib

    import grimp

    graph = grimp.build_graph(*PACKAGES, exclude_type_checking_imports=True)

    def package(module: str) -> str:
        parts = module.split(".")
        return ".".join(parts[:2]) if parts[0] == "framework" and len(parts) > 1 else parts[0]

    edges: dict[str, set[str]] = {}
    for module in graph.modules:
        for imported in graph.find_modules_directly_imported_by(module):
            if package(module) != package(imported):
                edges.setdefault(package(module), set()).add(package(imported))
    try:
        order = list(graphlib.TopologicalSorter(edges).static_order())
    except graphlib.CycleError as exc:
        raise AssertionError(f"import cycle between packages: {' -> '.join(exc.args[1])}") from None
    rank = {name: i for i, name in enumerate(order)}  # a package comes after every package it imports
    assert rank["framework.core"] < rank["framework.data"] < rank["methods"]
    assert rank["framework.core"] < rank["backbones"] < rank["methods"] < rank["framework.cli"]


def test_no_module_uses_another_module_s_private_names() -> None:
    """``from x import _name`` and ``x._name`` (x another dcvla module) appear nowhere in the packages."""
    import ast

    modules = {}
    for package in PACKAGES:
        for path in (REPO / package).rglob("*.py"):
            name = ".".join(path.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")
            modules[name] = path
    found = []
    for path in modules.values():
        tree = ast.parse(path.read_text())
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in PACKAGES:
                for alias in node.names:
                    if alias.name.startswith("_") and not alias.name.startswith("__"):
                        found.append(f"{path}:{node.lineno}: from {node.module} import {alias.name}")
                    if f"{node.module}.{alias.name}" in modules:
                        aliases[alias.asname or alias.name] = alias.name
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.split(".")[0] in PACKAGES and alias.asname:
                        aliases[alias.asname] = alias.name
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
                private = node.attr.startswith("_") and not node.attr.startswith("__")
                if node.value.id in aliases and private:
                    found.append(f"{path}:{node.lineno}: {node.value.id}.{node.attr}")
    assert not found, "\n".join(found)
