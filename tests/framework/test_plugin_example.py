"""The documented plugin example is installed with pip and found through its ``dcvla.methods`` entry point."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import REPO, write_experiment

EXAMPLE = REPO / "docs" / "examples" / "dcvla-goal-image"


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The example package pip-installed (not imported from its source tree) into a private target dir."""
    target = tmp_path_factory.mktemp("site")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--disable-pip-version-check",
            "--target",
            str(target),
            str(EXAMPLE),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    assert list(target.glob("dcvla_goal_image-*.dist-info/entry_points.txt")), "entry points not installed"
    return target


def _dcvla(args: list[str], site: Path, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(REPO)])}
    return subprocess.run(
        [sys.executable, "-m", "framework.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=300,
    )


def test_plugin_is_listed_only_when_installed(plugin_site: Path, tmp_path: Path) -> None:
    listed = _dcvla(["methods", "--json"], plugin_site, tmp_path)
    assert listed.returncode == 0, listed.stderr
    names = {entry["name"]: entry["config"] for entry in json.loads(listed.stdout)}
    assert names["goal_image"] == "dcvla_goal_image.config.GoalImageConfig"
    assert "no_demo" in names

    empty = tmp_path / "empty"
    empty.mkdir()
    without = _dcvla(["methods", "--json"], empty, tmp_path)
    assert "goal_image" not in {e["name"] for e in json.loads(without.stdout)}


def test_plugin_trains_through_the_cli(plugin_site: Path, tmp_path: Path, tiny_datasets) -> None:
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=3, checkpoint_every=3)
    result = _dcvla(
        [
            "train",
            str(exp),
            "--set",
            "method.type=goal_image",
            "--out",
            str(tmp_path / "run"),
            "--no-progress",
        ],
        plugin_site,
        tmp_path,
    )
    assert result.returncode == 0, result.stderr
    records = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert len(records) == 3 and all("loss/chunk_mean" in r for r in records)
    assert (tmp_path / "run" / "checkpoints" / "step_00000003" / "model.safetensors").is_file()


def test_plugin_config_errors_are_reported_by_validate(
    plugin_site: Path, tmp_path: Path, tiny_datasets
) -> None:
    """A cross-field rule of a plugin's config is a validator: `dcvla validate` names the key path."""
    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets)
    raw = exp.read_text().replace("type: no_demo", "type: goal_image\n  image_size: 30\n  patch_size: 8")
    exp.write_text(raw)
    result = _dcvla(["validate", str(exp)], plugin_site, tmp_path)
    assert result.returncode != 0
    assert "method" in result.stdout + result.stderr
    assert "image_size (30) must be a multiple of patch_size (8)" in result.stdout + result.stderr
