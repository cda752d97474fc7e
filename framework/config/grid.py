"""Expansion of an experiment file's ``grid:`` block into runs.

A grid maps axis names to ``{dotted.key: [values, ...]}``::

    grid:
      tokens: {method.n_tokens: [0, 8, 16]}
      loss:                                   # one axis, two keys: zipped, 2 points (not 4)
        method.loss_weight: [0.1, 0.0]
        method.use_head: [true, false]
      seed: {train.seed: [0, 1]}              # 3 x 2 x 2 = 12 runs

Axes are crossed in file order (the last axis varies fastest); the keys inside one axis are zipped and
need lists of equal length. An axis whose value is ``null`` is dropped (``--set grid.seed=null``), and
``grid: null`` or ``grid: {}`` means one run.

Run names are ``<name>/<axis>=<label>,<axis>=<label>,...``; the label is the axis's first key's value:
``true``/``false`` for booleans, ``format(v, "g")`` for numbers (``1e-4`` -> ``0.0001``), strings as they
are, a mapping with a ``type`` key (a whole ``method:`` section) by that type, with characters outside
``[A-Za-z0-9_.-]`` replaced by ``_``. When an axis has another value that is not a scalar (list, mapping,
null), an empty string, or two values with the same label, the whole axis is labelled by index (``0``,
``1``, ...) instead.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass
from typing import Any

from framework.core.errors import ConfigError
from framework.core.overrides import split_key
from framework.core.validation import describe

_AXIS_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")
_LABEL_INVALID = re.compile(r"[^A-Za-z0-9_.\-]")
_RESERVED_ROOTS = ("name", "base", "grid")


@dataclass(frozen=True)
class Axis:
    """One grid axis: zipped keys and their value lists (all of the same length)."""

    name: str
    keys: tuple[str, ...]
    values: tuple[list[Any], ...]

    def __len__(self) -> int:
        return len(self.values[0])


def parse_grid(grid: Any, source: str) -> list[Axis]:
    """Validate a ``grid:`` block and return its axes in file order (``null`` axes dropped).

    Raises:
        ConfigError: Naming ``grid``, ``grid.<axis>`` or ``grid.<axis>.<key>``: not a mapping, a bad axis
            name, an empty or non-list value list, zipped lists of different lengths, a reserved key
            (``name``, ``base``, ``grid``), or a key swept by two axes.
    """
    if grid is None:
        return []
    if not isinstance(grid, dict):
        message = f"expected a mapping of axis names to {{dotted.key: [values]}}, got {describe(grid)}"
        raise ConfigError(source, "grid", message)
    axes = [_parse_axis(name, spec, source) for name, spec in grid.items() if spec is not None]
    _check_overlaps(axes, source)
    return axes


def _parse_axis(name: Any, spec: Any, source: str) -> Axis:
    if not isinstance(name, str) or not _AXIS_NAME.match(name):
        raise ConfigError(
            source, f"grid.{name}", "axis names may use only letters, digits, '_', '.', '-' (they name runs)"
        )
    where = f"grid.{name}"
    if not isinstance(spec, dict) or not spec:
        example = f"{name}: {{train.seed: [0, 1]}}"
        message = f"expected a non-empty mapping {{dotted.key: [values]}} (e.g. {example})"
        message += f", got {describe(spec)}"
        raise ConfigError(source, where, message)
    for key, values in spec.items():
        _check_key(name, key, values, source)
    lengths = {key: len(values) for key, values in spec.items()}
    if len(set(lengths.values())) > 1:
        counts = ", ".join(f"{key} has {n}" for key, n in lengths.items())
        raise ConfigError(
            source, where, f"keys inside one axis are zipped and need lists of equal length: {counts} values"
        )
    return Axis(name=name, keys=tuple(spec), values=tuple(spec.values()))


def _check_key(axis: str, key: Any, values: Any, source: str) -> None:
    where = f"grid.{axis}.{key}"
    if not isinstance(key, str):
        raise ConfigError(source, where, f"expected a dotted key (str), got {describe(key)}")
    parts = split_key(key, source)
    if parts[0] in _RESERVED_ROOTS:
        raise ConfigError(source, where, f"'{parts[0]}' cannot be swept by a grid")
    if not isinstance(values, list):
        raise ConfigError(
            source, where, f"expected a list of values (write [value] for one value), got {describe(values)}"
        )
    if not values:
        raise ConfigError(source, where, "empty list: an axis needs at least one value")


def overlaps(key: str, other: str) -> bool:
    """Whether setting one dotted key changes the value at the other (equal, or one contains the other)."""
    return key == other or key.startswith(other + ".") or other.startswith(key + ".")


def _check_overlaps(axes: list[Axis], source: str) -> None:
    seen: list[tuple[str, str]] = []
    for axis in axes:
        for key in axis.keys:
            for other_axis, other_key in seen:
                if overlaps(key, other_key):
                    raise ConfigError(
                        source,
                        f"grid.{axis.name}.{key}",
                        f"overlaps grid.{other_axis}.{other_key}: a key may be swept by one axis only",
                    )
            seen.append((axis.name, key))


def _label(value: Any) -> str | None:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        text = format(value, "g").replace("e+", "e")
    elif isinstance(value, str):
        text = value
    elif isinstance(value, dict) and isinstance(value.get("type"), str):
        text = value["type"]  # a whole method/backbone section: labelled by its registered type
    else:
        return None
    return _LABEL_INVALID.sub("_", text) or None


def axis_labels(values: list[Any]) -> list[str]:
    """Run-name labels for the values of an axis's first key (indices when not unique scalars)."""
    labels = [_label(value) for value in values]
    if None in labels or len(set(labels)) < len(labels):
        return [str(i) for i in range(len(values))]
    return [label for label in labels if label is not None]


def expand_grid(raw: dict[str, Any], grid: Any, source: str) -> list[tuple[str, dict[str, Any]]]:
    """Expand a grid into ``(run_name, point)`` pairs, ``point`` mapping dotted keys to values.

    Args:
        raw: The experiment dict without its ``grid`` key; ``raw["name"]`` is the run-name prefix.
        grid: The ``grid:`` block (None or ``{}``: a single run named ``raw["name"]`` with an empty point).
        source: The experiment file, for error messages.

    Returns:
        One pair per run, in deterministic order (axes crossed in file order, last axis fastest).

    Raises:
        ConfigError: An invalid grid (see :func:`parse_grid`).
    """
    prefix = raw.get("name") if isinstance(raw.get("name"), str) else ""
    axes = parse_grid(grid, source)
    if not axes:
        return [(prefix, {})]
    labels = [axis_labels(axis.values[0]) for axis in axes]
    runs: list[tuple[str, dict[str, Any]]] = []
    for indices in itertools.product(*(range(len(axis)) for axis in axes)):
        point: dict[str, Any] = {}
        parts = []
        for axis, axis_label, i in zip(axes, labels, indices, strict=True):
            point.update({key: values[i] for key, values in zip(axis.keys, axis.values, strict=True)})
            parts.append(f"{axis.name}={axis_label[i]}")
        runs.append(("/".join(filter(None, [prefix, ",".join(parts)])), point))
    return runs
