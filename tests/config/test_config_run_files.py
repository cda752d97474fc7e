"""Run-directory files (resolved config, provenance, rerun command) and ``validate_paths``."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from framework.config.loader import (
    dump_config,
    load_experiment,
    load_raw,
    resolve,
    validate_paths,
)
from framework.core.errors import ConfigError
from framework.rundir.layout import rerun_command, write_run_files


@pytest.fixture(autouse=True)
def _no_git_above_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))


def _git(repo: Path, *args: str) -> str:
    command = ["git", "-c", "user.name=test", "-c", "user.email=test@example.com", *args]
    return subprocess.run(command, cwd=repo, check=True, capture_output=True, text=True).stdout.strip()


def test_write_run_files_in_a_git_repo(write, tmp_path, minimal, registries):
    path = write("repo/exp.yaml", minimal + "grid:\n  seed: {train.seed: [0, 1]}\n")
    repo = path.parent
    _git(repo, "init", "-q")
    _git(repo, "add", "exp.yaml")
    _git(repo, "commit", "-q", "-m", "experiment")
    run = load_experiment(path, **registries)[1]
    run_dir = tmp_path / "outputs" / "exp" / "seed=1"
    command = rerun_command(run_dir)
    write_run_files(run_dir, run, command)

    assert sorted(p.name for p in run_dir.iterdir()) == ["config.yaml", "run.json"]
    assert (run_dir / "config.yaml").read_text() == dump_config(run.config)
    saved = run_dir / "config.yaml"
    assert resolve(load_raw(saved), str(saved), **registries) == run.config
    info = json.loads((run_dir / "run.json").read_text())
    assert info["name"] == "exp/seed=1"
    assert info["source"] == str(path)
    assert info["grid_point"] == {"train.seed": 1}
    assert info["git_commit"] == _git(repo, "rev-parse", "HEAD") and len(info["git_commit"]) == 40
    assert info["git_dirty"] is False
    assert info["command"] == command
    assert info["created"].endswith("+00:00")
    keys = {"name", "source", "grid_point", "git_commit", "git_dirty", "command", "created", "dcvla_version"}
    assert set(info) == keys

    path.write_text(path.read_text() + "description: changed\n")
    write_run_files(run_dir, run, command)
    assert json.loads((run_dir / "run.json").read_text())["git_dirty"] is True


def test_write_run_files_outside_git(write, tmp_path, minimal, registries):
    run = load_experiment(write("plain/exp.yaml", minimal), **registries)[0]
    write_run_files(tmp_path / "run", run, "dcvla train x")
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["git_commit"] is None and info["git_dirty"] is None and info["grid_point"] == {}


def test_rerun_command_quotes_paths():
    assert rerun_command(Path("out/my run")) == "dcvla train 'out/my run/config.yaml' --out 'out/my run'"
    assert rerun_command("out/a") == "dcvla train out/a/config.yaml --out out/a"


def test_validate_paths(write, tmp_path, minimal, registries):
    write("exps/good.yaml", minimal + "grid:\n  seed: {train.seed: [0, 1]}\n")
    write("exps/sub/other.yml", "base: ../_base/common.yaml\nname: other\n")
    write("exps/_base/common.yaml", minimal.replace("name: exp\n", ""))
    write("exps/_partial.yaml", "train: {steps: 3}\n")
    write("exps/bad.yaml", minimal.replace("steps: 10", "stepz: 10"))
    write("exps/.hidden/skipped.yaml", "not: valid\n")
    write("exps/notes.txt", "ignored")
    results = dict(validate_paths([tmp_path / "exps", tmp_path / "missing"], **registries))
    exps = tmp_path / "exps"
    assert list(results) == [
        str(exps / "_partial.yaml"),
        str(exps / "bad.yaml"),
        str(exps / "good.yaml"),
        str(exps / "_base" / "common.yaml"),
        str(exps / "sub" / "other.yml"),
        str(tmp_path / "missing"),
    ]
    assert [run.name for run in results[str(exps / "good.yaml")]] == ["exp/seed=0", "exp/seed=1"]
    assert [run.name for run in results[str(exps / "sub" / "other.yml")]] == ["other"]
    assert results[str(exps / "_partial.yaml")] == [] and results[str(exps / "_base" / "common.yaml")] == []
    bad = results[str(exps / "bad.yaml")]
    assert isinstance(bad, ConfigError) and bad.key_path == "train.stepz"
    assert "no such file" in str(results[str(tmp_path / "missing")])
    assert validate_paths([write("empty/x.txt", "").parent], **registries) == []


def test_validate_paths_checks_explicit_partial_files(write, registries):
    broken = write("_broken.yaml", "a: [1,\n")
    [(name, error)] = validate_paths([broken], **registries)
    assert name == str(broken) and isinstance(error, ConfigError) and "invalid YAML" in str(error)
