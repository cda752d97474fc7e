"""The YAML dialect of experiment files and edits of raw (not yet validated) config dicts.

Experiment files, ``--set`` values and grid values are all read with :func:`yaml_load`, which is PyYAML's
safe loader with three changes, so that a value means the same thing wherever it is written:

* Scientific notation without a dot is a float: ``1e-4``, ``5e3``, ``-2E+6`` (PyYAML reads them as strings).
* Only ``true``/``false`` (any case pattern YAML allows: ``True``, ``TRUE``) are booleans, as in YAML 1.2;
  ``yes``/``no``/``on``/``off`` stay strings, so ``mixed_precision: no`` is the string ``"no"``.
* A key repeated in one mapping is an error (PyYAML silently keeps the last one).

A dotted key ``a.b.c`` addresses ``raw["a"]["b"]["c"]``; it is the syntax of ``--set a.b.c=value`` and of
the keys of a ``grid:`` axis.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Iterable
from typing import Any

import yaml
from yaml.constructor import ConstructorError

from framework.core.errors import ConfigError
from framework.core.validation import describe

_BOOL_TAG = "tag:yaml.org,2002:bool"
_FLOAT_TAG = "tag:yaml.org,2002:float"
_MERGE_TAG = "tag:yaml.org,2002:merge"
_BOOL = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
_SCI_FLOAT = re.compile(
    r"^(?:[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+|[-+]?\.[0-9][0-9_]*[eE][-+]?[0-9]+)$"
)
_SCI_FIRST_CHARS = list("-+.0123456789")


class ExperimentLoader(yaml.SafeLoader):
    """PyYAML safe loader with scientific-notation floats, YAML 1.2 booleans and duplicate-key errors."""

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict[Any, Any]:
        """Build a mapping, raising on a key that appears twice (``<<`` merge keys may be overridden)."""
        if isinstance(node, yaml.MappingNode):
            first_line: dict[Any, int] = {}
            for key_node, _ in node.value:
                if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == _MERGE_TAG:
                    continue
                key = self.construct_object(key_node)
                if key in first_line:
                    raise ConstructorError(
                        "while constructing a mapping",
                        node.start_mark,
                        f"duplicate key {key!r} (first set on line {first_line[key] + 1})",
                        key_node.start_mark,
                    )
                first_line[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


class ExperimentDumper(yaml.SafeDumper):
    """PyYAML safe dumper that quotes every string :class:`ExperimentLoader` would read as another type.

    It keeps the YAML 1.1 resolvers (so ``"no"`` is quoted and other YAML tools read the file the same way)
    and adds the scientific-float one (so the string ``"1e-4"`` is quoted). Lists of scalars are written
    in flow style (``[0.95, 0.999]``).
    """


def _use_yaml12_booleans(loader: type[yaml.SafeLoader]) -> None:
    loader.yaml_implicit_resolvers = {
        first: [(tag, regexp) for tag, regexp in resolvers if tag != _BOOL_TAG]
        for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }
    loader.add_implicit_resolver(_BOOL_TAG, _BOOL, list("tTfF"))


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    flow = all(isinstance(item, str | int | float | bool) or item is None for item in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_use_yaml12_booleans(ExperimentLoader)
ExperimentLoader.add_implicit_resolver(_FLOAT_TAG, _SCI_FLOAT, _SCI_FIRST_CHARS)
ExperimentDumper.add_implicit_resolver(_FLOAT_TAG, _SCI_FLOAT, _SCI_FIRST_CHARS)
ExperimentDumper.add_representer(list, _represent_list)


def yaml_load(text: str, source: str) -> Any:
    """Parse YAML ``text`` with :class:`ExperimentLoader`.

    Args:
        text: The YAML document.
        source: Where the text came from (file path or ``"--set"``), used in error messages.

    Raises:
        ConfigError: A syntax error or duplicate key; the message gives the line and column.
    """
    try:
        return yaml.load(text, Loader=ExperimentLoader)  # a SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        context = f" ({exc.context})" if exc.context and exc.problem else ""
        raise ConfigError(source, "", f"invalid YAML{where}: {exc.problem or exc.context}{context}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(source, "", f"invalid YAML: {exc}") from None


def yaml_dump(data: Any) -> str:
    """Dump ``data`` with :class:`ExperimentDumper`, keeping the key order of the dicts."""
    return yaml.dump(data, Dumper=ExperimentDumper, sort_keys=False, allow_unicode=True, width=110)


def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Return ``base`` updated by ``override``: dicts merge recursively, lists and scalars replace.

    Neither argument is modified; the result shares no mutable values with them.
    """
    merged = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def split_key(key: str, source: str) -> list[str]:
    """Split a dotted key into its parts.

    Raises:
        ConfigError: An empty part (``"a..b"``, ``".a"``) or whitespace inside a part.
    """
    parts = key.split(".")
    if not all(parts) or any(part != part.strip() or " " in part for part in parts):
        raise ConfigError(source, key, "invalid dotted key: expected names separated by '.', e.g. train.lr")
    return parts


def set_dotted(raw: dict[str, Any], key: str, value: Any, source: str) -> None:
    """Set ``raw[a][b][c] = value`` for ``key = "a.b.c"`` in place, creating missing (or null) mappings.

    Raises:
        ConfigError: A prefix of the key holds a value that is not a mapping.
    """
    parts = split_key(key, source)
    node = raw
    for depth, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        elif not isinstance(child, dict):
            prefix = ".".join(parts[: depth + 1])
            message = f"cannot set {key!r}: {prefix!r} is {describe(child)}, not a mapping"
            raise ConfigError(source, prefix, message)
        node = child
    node[parts[-1]] = copy.deepcopy(value)


def parse_override(text: str, source: str = "--set") -> tuple[str, Any]:
    """Parse ``"dotted.key=value"``; the value is YAML (``3`` int, ``1e-4`` float, ``[1, 2]`` list, ``null``).

    Raises:
        ConfigError: No ``=``, an invalid key, an invalid YAML value, or a key that cannot be overridden.
    """
    key, sep, value_text = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(source, "", f"{text!r}: expected dotted.key=value, e.g. train.lr=1e-4")
    split_key(key, source)
    if key == "base" or key.startswith("base."):
        raise ConfigError(source, key, "'base' cannot be overridden (it is read before overrides apply)")
    value = yaml_load(value_text, f"{source} {key}") if value_text.strip() else None
    return key, value


def apply_overrides(raw: dict[str, Any], overrides: Iterable[str], source: str = "--set") -> dict[str, Any]:
    """Return a copy of ``raw`` with each ``"dotted.key=value"`` override applied in order.

    Args:
        raw: Raw experiment dict (after ``base:`` merging).
        overrides: Strings like ``"train.lr=1e-4"`` or ``"method.layers=[1, 2]"``; ``key=`` sets null.
        source: Name used in error messages.

    Raises:
        ConfigError: A malformed override (see :func:`parse_override`) or a path through a non-mapping.
    """
    result = copy.deepcopy(raw)
    for text in overrides:
        key, value = parse_override(text, source)
        set_dotted(result, key, value, source)
    return result
