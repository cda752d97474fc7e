"""Loading, base merging, validation messages and the dump round trip of experiment files."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from framework.config.loader import (
    dump_config,
    load_experiment,
    load_raw,
    resolve,
)
from framework.core.errors import ConfigError, InvalidInputError
from framework.core.validation import ConfigValidationError


def _error(path: Path, registries, overrides=()) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_experiment(path, overrides, **registries)
    return info.value


def test_minimal_file_resolves(write, minimal, registries):
    runs = load_experiment(write("exp.yaml", minimal), **registries)
    assert [run.name for run in runs] == ["exp"]
    config = runs[0].config
    assert config.method.type == "_test_method"
    assert config.method.n_tokens == 4
    assert config.backbone.hidden == 8
    assert config.train.steps == 10
    assert runs[0].point == {}


def test_unknown_top_level_key(write, minimal, registries):
    path = write("exp.yaml", minimal + "descripton: hello\n")
    error = _error(path, registries)
    assert isinstance(error, InvalidInputError) and error.exit_code == 2
    assert error.source == str(path)
    assert error.key_path == "descripton"
    assert str(error).startswith(f"{path}: descripton: unknown key")
    assert "did you mean 'description'?" in str(error)


@pytest.mark.parametrize(
    ("section", "key", "key_path", "suggestion"),
    [
        ("train", "lrr: 0.1", "train.lrr", "lr"),
        ("method", "n_token: 3", "method.n_token", "n_tokens"),
        ("data", "synthetic: {num_task: 3}", "data.synthetic.num_task", "num_tasks"),
    ],
)
def test_unknown_nested_key(write, minimal, registries, section, key, key_path, suggestion):
    text = minimal.replace(f"{section}: {{", f"{section}: {{{key}, ")
    path = write("exp.yaml", text)
    error = _error(path, registries)
    assert error.key_path == key_path
    assert f"{path}: {key_path}: unknown key" in str(error)
    assert f"did you mean '{suggestion}'?" in str(error)


def test_unknown_key_without_close_match_lists_valid_keys(write, minimal, registries):
    error = _error(write("exp.yaml", minimal.replace("hidden", "x") + "zzzz: 1\n"), registries)
    assert "valid keys: name, description" in str(error)


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ('"ten"', "wrong type (expected int, got str 'ten')"),
        ("1.5", "wrong type (expected int, got float 1.5)"),
        ("true", "wrong type (expected int, got bool True)"),
        ("0", "value should be greater than or equal to 1 (got int 0)"),
    ],
)
def test_wrong_type_of_train_steps(write, minimal, registries, value, expected):
    path = write("exp.yaml", minimal.replace("steps: 10", f"steps: {value}"))
    error = _error(path, registries)
    assert error.key_path == "train.steps"
    assert str(error) == f"{path}: train.steps: {expected}"


def test_wrong_types_in_method_and_literal(write, minimal, registries):
    text = minimal.replace("type: _test_method}", "type: _test_method, use_head: 'yes', layers: [1, x]}")
    text += "output_dir: 3\n"
    text = text.replace("warmup_steps: 0", "warmup_steps: 0, mixed_precision: bf17")
    path = write("exp.yaml", text)
    error = _error(path, registries)
    assert isinstance(error, ConfigValidationError)
    assert dict(error.errors) == {
        "method.use_head": "wrong type (expected bool (true/false), got str 'yes')",
        "method.layers[1]": "wrong type (expected int, got str 'x')",
        "train.mixed_precision": "invalid value (expected 'no', 'bf16' or 'auto', got str 'bf17')",
        "output_dir": "wrong type (expected str, got int 3)",
    }
    lines = str(error).splitlines()
    assert lines[0] == f"{path}: 4 errors:"
    assert all(line.startswith(f"  {path}: ") for line in lines[1:])


def test_unknown_method_type(write, minimal, registries):
    path = write("exp.yaml", minimal.replace("type: _test_method", "type: _test_methd"))
    error = _error(path, registries)
    assert error.key_path == "method.type"
    assert "unknown method '_test_methd'" in str(error)
    assert "did you mean '_test_method'?" in str(error)
    assert "available: _test_method, _test_other" in str(error)


@pytest.mark.parametrize(
    ("method", "message"),
    [
        ("{n_tokens: 3}", "method.type: required key missing"),
        ("{type: 3}", "method.type: wrong type (got int 3)"),
        ("_test_method", "method: got str '_test_method' (expected a mapping with `type:`"),
    ],
)
def test_bad_method_section(write, minimal, registries, method, message):
    path = write("exp.yaml", minimal.replace("{type: _test_method}", method))
    error = _error(path, registries)
    assert f"{path}: {message}" in str(error)
    assert "available: _test_method, _test_other" in str(error)


def test_missing_sections_and_model_validator(write, registries):
    path = write("exp.yaml", "name: exp\nbackbone: {type: _test_backbone}\ntrain: {steps: 5}\n")
    error = _error(path, registries)
    assert isinstance(error, ConfigValidationError)
    messages = dict(error.errors)
    assert messages["method"].startswith("required key missing")
    assert messages["data"] == "required key missing (expected mapping)"
    assert messages["train"] == "warmup_steps (2500) must be <= steps (5)"


def test_scientific_floats_and_yaml12_booleans(write, minimal, registries):
    text = minimal.replace("warmup_steps: 0", "warmup_steps: 0, lr: 3e-4, eps: 5E-9, mixed_precision: no")
    config = load_experiment(write("exp.yaml", text), **registries)[0].config
    assert config.train.lr == pytest.approx(3e-4)
    assert config.train.eps == pytest.approx(5e-9)
    assert config.train.mixed_precision == "no"


def test_yaml_syntax_error_names_file_and_line(write, registries):
    path = write("exp.yaml", "name: exp\ntrain:\n  steps: [1, 2\n  lr: 3\n")
    error = _error(path, registries)
    assert error.source == str(path)
    assert str(error).startswith(f"{path}: invalid YAML at line 4")


def test_duplicate_key_is_an_error(write, minimal, registries):
    path = write("exp.yaml", minimal + "name: again\n")
    error = _error(path, registries)
    assert "line 6" in str(error) and "duplicate key 'name' (first set on line 1)" in str(error)


@pytest.mark.parametrize(
    ("text", "message"),
    [("", "empty file"), ("- a\n- b\n", "the top level must be a mapping of keys, got list")],
)
def test_top_level_must_be_a_mapping(write, text, message):
    path = write("exp.yaml", text)
    with pytest.raises(ConfigError, match=message):
        load_raw(path)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_raw(tmp_path / "nope.yaml")


def test_base_merge(write, registries):
    write(
        "_base/common.yaml",
        """\
        name: base_name
        description: from base
        backbone: {type: _test_backbone, hidden: 16}
        method: {type: _test_method, n_tokens: 8, layers: [1, 2, 3]}
        data: {dataset: data/robot, cameras: [a, b], synthetic: {num_tasks: 2, seed: 7}}
        train: {steps: 100, lr: 0.001, warmup_steps: 0}
        """,
    )
    path = write(
        "exp.yaml",
        """\
        base: _base/common.yaml
        name: child
        method: {layers: [4]}
        data: {cameras: [c], synthetic: {seed: 8}}
        train: {steps: 200}
        """,
    )
    raw = load_raw(path)
    assert "base" not in raw
    assert raw["name"] == "child"
    assert raw["method"] == {"type": "_test_method", "n_tokens": 8, "layers": [4]}
    assert raw["data"]["cameras"] == ["c"]
    assert raw["data"]["synthetic"] == {"num_tasks": 2, "seed": 8}
    assert raw["train"] == {"steps": 200, "lr": 0.001, "warmup_steps": 0}
    config = load_experiment(path, **registries)[0].config
    assert (config.description, config.backbone.hidden, config.train.steps) == ("from base", 16, 200)


def test_base_of_base_names_both_files(write):
    write("grand.yaml", "name: g\n")
    base = write("base.yaml", "base: grand.yaml\nname: b\n")
    child = write("sub/child.yaml", "base: ../base.yaml\nname: c\n")
    with pytest.raises(ConfigError) as info:
        load_raw(child)
    message = str(info.value)
    assert info.value.key_path == "base"
    assert message.startswith(f"{base}: base: a base file may not have a base")
    assert str(child) in message
    assert base.name in message


def test_missing_base_file(write):
    child = write("child.yaml", "base: nope.yaml\nname: c\n")
    with pytest.raises(ConfigError, match=r"child.yaml: base: base file .*nope.yaml' not found"):
        load_raw(child)


def test_dataset_paths(write, tmp_path, registries):
    write("bases/common.yaml", "data: {dataset: ./robot, demo_dataset: ../demos}\n")
    text = "base: ../bases/common.yaml\nname: exp\nbackbone: {type: _test_backbone}\n"
    text += "method: {type: _test_method}\ntrain: {steps: 10, warmup_steps: 0}\n"
    path = write("exps/exp.yaml", text)
    data = load_experiment(path, **registries)[0].config.data
    assert data.dataset == str(tmp_path / "bases" / "robot")  # relative to the base that set it
    assert data.demo_dataset == str(tmp_path / "demos")
    data = load_experiment(path, ["data.dataset=./here", "data.demo_dataset=cwd/demos"], **registries)[0]
    assert data.config.data.dataset == str(tmp_path / "exps" / "here")  # relative to the experiment file
    assert data.config.data.demo_dataset == "cwd/demos"  # relative to the working directory


def test_resolve_refuses_unexpanded_grid(registries, minimal):
    with pytest.raises(ConfigError, match="grid"):
        resolve({"grid": {"a": {"train.seed": [1]}}}, "x.yaml", **registries)


def test_dump_round_trip(write, tmp_path, minimal, registries):
    text = minimal.replace(
        "type: _test_method}", "type: _test_method, weight: 1e-5, layers: [3], use_head: false}"
    )
    text = text.replace(
        "warmup_steps: 0", "warmup_steps: 0, lr: 2e-4, grad_clip: null, mixed_precision: 'no'"
    )
    text += "description: '1e-4'\ndata: {dataset: ./robot, cameras: [top, wrist], synthetic: {seed: 3}}\n"
    text = text.replace("data: {dataset: data/robot}\n", "")
    config = load_experiment(write("exp.yaml", text), **registries)[0].config
    dumped = dump_config(config)
    assert dumped.index("type: _test_method") < dumped.index("n_tokens")
    assert "description: '1e-4'" in dumped
    copy = write("elsewhere/config.yaml", dumped)
    again = resolve(load_raw(copy), str(copy), **registries)
    assert again == config
    assert type(again.method) is type(config.method)
    assert dump_config(again) == dumped


def test_loader_does_not_import_torch():
    code = "import sys, framework.config.loader; sys.exit('torch' in sys.modules)"
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root)}
    assert subprocess.run([sys.executable, "-c", code], env=env, check=False).returncode == 0
