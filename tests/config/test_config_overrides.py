"""``--set dotted.key=value`` overrides and the YAML value dialect."""

from __future__ import annotations

import pytest

from framework.config.loader import apply_overrides, load_experiment
from framework.core.errors import ConfigError
from framework.core.overrides import deep_merge, yaml_load

RAW = {"train": {"steps": 10, "lr": 0.1}, "data": {"dataset": "d"}}


@pytest.mark.parametrize(
    ("override", "section", "key", "expected"),
    [
        ("train.steps=20", "train", "steps", 20),
        ("train.lr=1e-4", "train", "lr", 1e-4),
        ("train.lr=5e3", "train", "lr", 5000.0),
        ("train.lr=0.5", "train", "lr", 0.5),
        ("train.lr=-2E+6", "train", "lr", -2e6),
        ("train.use=false", "train", "use", False),
        ("train.mixed_precision=no", "train", "mixed_precision", "no"),
        ("data.dataset=some dir/x", "data", "dataset", "some dir/x"),
        ("data.dataset='1e-4'", "data", "dataset", "1e-4"),
        ("data.cameras=[top, wrist]", "data", "cameras", ["top", "wrist"]),
        ("data.episodes=[1, 2]", "data", "episodes", [1, 2]),
        ("train.grad_clip=null", "train", "grad_clip", None),
        ("train.grad_clip=", "train", "grad_clip", None),
        ("  train.steps = 3", "train", "steps", 3),
    ],
)
def test_override_values(override, section, key, expected):
    result = apply_overrides(RAW, [override])
    value = result[section][key]
    assert value == expected and type(value) is type(expected)


def test_overrides_create_nested_keys_and_keep_input():
    result = apply_overrides(RAW, ["data.synthetic.seed=3", "method={type: x}", "method.n=2"])
    assert result["data"] == {"dataset": "d", "synthetic": {"seed": 3}}
    assert result["method"] == {"type": "x", "n": 2}
    assert RAW == {"train": {"steps": 10, "lr": 0.1}, "data": {"dataset": "d"}}


def test_later_override_wins():
    assert apply_overrides(RAW, ["train.steps=1", "train.steps=2"])["train"]["steps"] == 2


@pytest.mark.parametrize(
    ("override", "key_path", "message"),
    [
        ("train.steps", "", "'train.steps': expected dotted.key=value"),
        ("=3", "", "expected dotted.key=value"),
        ("train..lr=3", "train..lr", "invalid dotted key"),
        (
            "train.steps.x=1",
            "train.steps",
            "cannot set 'train.steps.x': 'train.steps' is int 10, not a mapping",
        ),
        ("base=other.yaml", "base", "'base' cannot be overridden"),
        ("train.lr=[1,", "", "invalid YAML"),
    ],
)
def test_bad_overrides(override, key_path, message):
    with pytest.raises(ConfigError) as info:
        apply_overrides(RAW, [override])
    assert info.value.source.startswith("--set")
    assert info.value.key_path == key_path
    assert message in str(info.value)


def test_overrides_are_validated(write, minimal, registries):
    path = write("exp.yaml", minimal)
    config = load_experiment(path, ["train.steps=30", "method.weight=1e-3"], **registries)[0].config
    assert (config.train.steps, config.method.weight) == (30, 1e-3)
    config = load_experiment(path, ["method.type=_test_other"], **registries)[0].config
    assert (config.method.type, config.method.scale) == ("_test_other", 1.0)
    with pytest.raises(ConfigError) as info:
        load_experiment(path, ["train.stepz=3"], **registries)
    assert str(info.value).startswith(f"{path}: train.stepz: unknown key 'stepz' (did you mean 'steps'?)")
    with pytest.raises(ConfigError, match=r"method.weight: unknown key 'weight'"):
        load_experiment(path, ["method={type: _test_other, weight: 1}"], **registries)


def test_deep_merge():
    base = {"a": {"b": 1, "c": [1, 2]}, "d": 1}
    merged = deep_merge(base, {"a": {"c": [3]}, "e": {"f": 1}})
    assert merged == {"a": {"b": 1, "c": [3]}, "d": 1, "e": {"f": 1}}
    merged["a"]["b"] = 5
    assert base["a"]["b"] == 1


def test_yaml_dialect():
    assert yaml_load("[1e-4, 5e3, 1.0e4, .5e1, 10, yes, on, True, '5e3', 1_000]", "x") == [
        1e-4,
        5000.0,
        10000.0,
        5.0,
        10,
        "yes",
        "on",
        True,
        "5e3",
        1000,
    ]
