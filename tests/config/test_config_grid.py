"""``grid:`` expansion: crossed axes, zipped keys, run names and grid errors."""

from __future__ import annotations

import pytest

from framework.config.grid import axis_labels, expand_grid
from framework.config.loader import load_experiment
from framework.core.errors import ConfigError

GRID = """\
grid:
  tokens: {method.n_tokens: [0, 8, 16]}
  loss:
    method.weight: [0.1, 1e-4, 0.0]
    method.use_head: [true, true, false]
"""


def test_two_axes_with_a_zipped_axis(write, minimal, registries):
    runs = load_experiment(write("exp.yaml", minimal + GRID), **registries)
    assert [run.name for run in runs] == [
        f"exp/tokens={tokens},loss={loss}" for tokens in (0, 8, 16) for loss in ("0.1", "0.0001", "0")
    ]
    values = [(r.config.method.n_tokens, r.config.method.weight, r.config.method.use_head) for r in runs]
    assert values[:3] == [(0, 0.1, True), (0, 1e-4, True), (0, 0.0, False)]
    assert values[-1] == (16, 0.0, False)
    assert runs[4].point == {"method.n_tokens": 8, "method.weight": 1e-4, "method.use_head": True}
    assert all(run.config.name == "exp" and run.config.train.steps == 10 for run in runs)


def test_names_are_deterministic(write, minimal, registries):
    path = write("exp.yaml", minimal + GRID)
    first = [(run.name, run.point) for run in load_experiment(path, **registries)]
    assert first == [(run.name, run.point) for run in load_experiment(path, **registries)]


def test_no_grid_is_one_run():
    assert expand_grid({"name": "exp"}, None, "f.yaml") == [("exp", {})]
    assert expand_grid({"name": "exp"}, {}, "f.yaml") == [("exp", {})]


@pytest.mark.parametrize(
    ("values", "labels"),
    [
        ([True, False], ["true", "false"]),
        ([1e-4, 2.5, 3, 1e20, -1], ["0.0001", "2.5", "3", "1e20", "-1"]),
        (["a/b", "c d", "ok-1.x"], ["a_b", "c_d", "ok-1.x"]),
        ([[1, 2], [3]], ["0", "1"]),
        ([None, 5], ["0", "1"]),
        (["a/b", "a_b"], ["0", "1"]),  # labels collide after sanitizing
        ([0.1234567, 0.1234568], ["0", "1"]),  # collide after formatting
        ([""], ["0"]),
        ([{"type": "vid2robot", "vvcl": False}, {"type": "uniskill"}], ["vid2robot", "uniskill"]),
        ([{"type": "seetraceact"}, {"type": "seetraceact", "trace": "none"}], ["0", "1"]),  # same type
        ([{"size": 3}], ["0"]),  # a mapping without a type
    ],
)
def test_labels(values, labels):
    assert axis_labels(values) == labels


def test_labels_come_from_the_first_key_of_an_axis():
    grid = {"loss": {"method.use_head": [True, False], "method.weight": [0.1, 0.0]}}
    assert [name for name, _ in expand_grid({"name": "e"}, grid, "f.yaml")] == ["e/loss=true", "e/loss=false"]


@pytest.mark.parametrize(
    ("grid", "key_path", "message"),
    [
        (
            {"loss": {"method.weight": [0.1, 0.2], "method.use_head": [True]}},
            "grid.loss",
            "method.weight has 2",
        ),
        ({"seed": {"train.seed": []}}, "grid.seed.train.seed", "empty list"),
        ({"seed": {"train.seed": 3}}, "grid.seed.train.seed", "expected a list of values"),
        ({"seed": [0, 1]}, "grid.seed", "expected a non-empty mapping"),
        ({"seed": {}}, "grid.seed", "expected a non-empty mapping"),
        ({"a b": {"train.seed": [0]}}, "grid.a b", "axis names may use only"),
        ({"n": {"name": ["x"]}}, "grid.n.name", "'name' cannot be swept"),
        ({"a": {"method": [{}]}, "b": {"method.n_tokens": [1]}}, "grid.b.method.n_tokens", "overlaps grid.a"),
        ([1, 2], "grid", "expected a mapping of axis names"),
    ],
)
def test_grid_errors(grid, key_path, message):
    with pytest.raises(ConfigError) as info:
        expand_grid({"name": "e"}, grid, "f.yaml")
    assert info.value.source == "f.yaml"
    assert info.value.key_path == key_path
    assert message in str(info.value)


def test_zipped_length_mismatch_names_axis_and_lengths(write, minimal, registries):
    text = minimal + "grid:\n  loss: {method.weight: [0.1, 0.2], method.use_head: [true, false, true]}\n"
    path = write("exp.yaml", text)
    with pytest.raises(ConfigError) as info:
        load_experiment(path, **registries)
    assert str(info.value) == (
        f"{path}: grid.loss: keys inside one axis are zipped and need lists of equal length: "
        "method.weight has 2, method.use_head has 3 values"
    )


def test_unknown_grid_key_names_the_grid_run(write, minimal, registries):
    path = write("exp.yaml", minimal + "grid:\n  lr: {train.lrr: [0.1, 0.2]}\n")
    with pytest.raises(ConfigError) as info:
        load_experiment(path, **registries)
    assert str(info.value) == (
        f"{path}: train.lrr: unknown key 'lrr' (did you mean 'lr'?) (grid run 'exp/lr=0.1': train.lrr=0.1)"
    )


def test_error_outside_the_grid_does_not_blame_it(write, minimal, registries):
    path = write("exp.yaml", minimal + "descripton: x\ngrid:\n  seed: {train.seed: [0, 1]}\n")
    with pytest.raises(ConfigError) as info:
        load_experiment(path, **registries)
    assert "grid run" not in str(info.value)


def test_overrides_and_grid(write, minimal, registries):
    path = write("exp.yaml", minimal + GRID + "  seed: {train.seed: [0, 1]}\n")
    assert len(load_experiment(path, **registries)) == 18
    runs = load_experiment(path, ["grid.tokens=null", "train.steps=20"], **registries)
    assert len(runs) == 6 and runs[0].name == "exp/loss=0.1,seed=0"
    assert {run.config.train.steps for run in runs} == {20}
    assert [run.name for run in load_experiment(path, ["grid=null"], **registries)] == ["exp"]
    with pytest.raises(ConfigError) as info:
        load_experiment(path, ["train.seed=3"], **registries)
    assert info.value.key_path == "train.seed"
    assert "grid axis 'seed'" in str(info.value) and "--set grid.seed=null" in str(info.value)
