"""Loading experiment files into validated runs, and the files that make a run directory reproducible.

Pipeline (:func:`load_experiment`): :func:`load_raw` (YAML, one optional ``base:``) ->
:func:`apply_overrides` (``--set dotted.key=value``) -> ``grid:`` expansion
(:func:`framework.config.grid.expand_grid`) -> :func:`resolve` (typed validation) for every grid point ->
a list of :class:`Run`.

Conventions:

* **Base files.** ``base: path`` (relative to the file that names it) is deep-merged under the file: mappings
  merge key by key, lists and scalars of the file replace the base's. A base may not have a ``base:`` itself.
* **Partial bases.** Files whose name starts with ``_`` (``_common.yaml``) and files in a folder whose name
  starts with ``_`` (``_base/``) are bases, not experiments: :func:`validate_paths` only checks that they
  parse, and does not validate them standalone.
* **Dataset paths.** ``data.dataset`` and ``data.demo_dataset`` starting with ``./`` or ``../`` are relative
  to the directory of the file that sets them (a base's paths stay relative to the base); :func:`resolve`
  makes them absolute. Any other relative path is relative to the current working directory at run time.
"""

from __future__ import annotations

import copy
import logging
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from framework.config.grid import expand_grid, overlaps, parse_grid
from framework.config.schema import ExperimentConfig
from framework.core.config import RegisteredConfig
from framework.core.errors import ConfigError, DcvlaError
from framework.core.overrides import (
    apply_overrides,
    deep_merge,
    parse_override,
    set_dotted,
    yaml_dump,
    yaml_load,
)
from framework.core.registry import BACKBONES, BENCHMARKS, METHODS, Registry, RegistryError
from framework.core.validation import ConfigValidationError, describe, translate_validation_error

__all__ = [
    "Run",
    "apply_overrides",
    "dump_config",
    "is_partial_base",
    "load_experiment",
    "load_raw",
    "resolve",
    "validate_paths",
]

log = logging.getLogger(__name__)

PATH_KEYS = ("dataset", "demo_dataset")  # keys of `data:` holding paths (see the module docstring)
_LOADER_KEYS = ("base", "grid")  # top-level keys consumed before validation
_PLACEHOLDER = RegisteredConfig.model_construct(type="?")  # stands in for a section that failed validation


@dataclass(frozen=True)
class Run:
    """One validated run of an experiment file.

    Attributes:
        name: Run name: the file's ``name``, plus ``/axis=label,...`` for a grid point.
        config: The fully resolved config.
        point: The dotted keys this grid point sets (empty without a grid).
        source: The experiment file it came from.
    """

    name: str
    config: ExperimentConfig
    point: dict[str, Any]
    source: str

    @property
    def labels(self) -> dict[str, str]:
        """The grid point as ``{axis: label}`` (read from the name's last segment; empty without a grid)."""
        if not self.point:
            return {}
        last = self.name.rsplit("/", 1)[-1]
        return dict(part.split("=", 1) for part in last.split(","))


# ----------------------------------------------------------------------------------------------- raw files


def _read_mapping(path: Path) -> dict[str, Any]:
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(source, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(source, "", f"cannot read the file: {exc}") from None
    data = yaml_load(text, source)
    if data is None:
        raise ConfigError(source, "", "empty file: expected a mapping of top-level keys (name, method, ...)")
    if not isinstance(data, dict):
        raise ConfigError(source, "", f"the top level must be a mapping of keys, got {describe(data)}")
    return data


def _is_file_relative(value: Any) -> bool:
    return isinstance(value, str) and value.startswith(("./", "../"))


def _rebase_paths(raw: dict[str, Any], from_dir: Path, to_dir: Path) -> None:
    """Rewrite ``./``/``../`` dataset paths of ``raw`` (relative to ``from_dir``) relative to ``to_dir``."""
    data = raw.get("data")
    if not isinstance(data, dict):
        return
    for key in PATH_KEYS:
        if _is_file_relative(data.get(key)):
            target = os.path.abspath(from_dir / data[key])
            try:
                relative = os.path.relpath(target, os.path.abspath(to_dir))
            except ValueError:  # another drive (Windows)
                data[key] = target
                continue
            data[key] = relative if relative.startswith("..") else f"./{relative}"


def load_raw(path: str | Path) -> dict[str, Any]:
    """Read an experiment file into a plain dict, merged over its ``base:`` file if it names one.

    Args:
        path: The experiment file.

    Returns:
        The merged dict without the ``base`` key (``grid`` is kept; see :func:`load_experiment`).

    Raises:
        ConfigError: Unreadable file, YAML syntax error (with line and column), a top level that is not a
            mapping, a missing base file, or a base that has a ``base:`` itself (naming both files).
    """
    path = Path(path)
    raw = _read_mapping(path)
    base = raw.pop("base", None)
    if base is None:
        return raw
    if not isinstance(base, str) or not base.strip():
        raise ConfigError(str(path), "base", f"expected a file path (str), got {describe(base)}")
    base_path = Path(os.path.normpath(path.parent / base))
    if not base_path.is_file():
        raise ConfigError(str(path), "base", f"base file {str(base_path)!r} not found")
    base_raw = _read_mapping(base_path)
    if base_raw.pop("base", None) is not None:
        raise ConfigError(
            str(base_path),
            "base",
            f"a base file may not have a base itself (it is the base of {str(path)!r}; one level only)",
        )
    _rebase_paths(base_raw, base_path.parent, path.parent)
    return deep_merge(base_raw, raw)


def _resolve_section(
    raw: dict[str, Any],
    section: str,
    registry: Registry[type],
    errors: list[tuple[str, str]],
    where: str | None = None,
) -> RegisteredConfig:
    """Validate ``raw[section]`` with the class its ``type:`` selects; errors are recorded, not raised.

    ``where``: the dotted path of ``raw[section]`` in the file (default: ``section``).
    """
    value = raw.get(section)
    section = where or section
    if not isinstance(value, dict):
        expected = f"a mapping with `type:` naming a registered {registry.kind}"
        got = "required key missing" if section not in raw else f"got {describe(value)}"
        errors.append((section, f"{got} (expected {expected}; available: {_available(registry)})"))
        return _PLACEHOLDER
    name = value.get("type")
    if not isinstance(name, str):
        got = "required key missing" if "type" not in value else f"wrong type (got {describe(name)})"
        expected = f"expected a {registry.kind} name; available: {_available(registry)}"
        errors.append((f"{section}.type", f"{got}: {expected}"))
        return _PLACEHOLDER
    try:
        cls = registry.get(name)
    except RegistryError as exc:
        errors.append((f"{section}.type", str(exc)))
        return _PLACEHOLDER
    if not (isinstance(cls, type) and issubclass(cls, RegisteredConfig)):
        origin = registry.origin(name)
        raise DcvlaError(f"{registry.kind} {name!r} ({origin}) is not a RegisteredConfig subclass")
    try:
        return cls.model_validate(value)
    except ValidationError as exc:
        errors.extend(translate_validation_error(exc, cls, section))
        return _PLACEHOLDER


_MIGRATED: set[str] = set()  # sources already told about data.tabletop


def _migrate_tabletop(data: dict[str, Any], source: str, errors: list[tuple[str, str]]) -> None:
    """Read the old ``data.tabletop: {...}`` as ``data.benchmark: {type: tabletop, ...}`` (in place).

    A ``data.tabletop`` beside a tabletop ``data.benchmark`` (e.g. an old-style ``--set`` or grid axis on a
    new file) overrides its keys.
    """
    old = data.pop("tabletop")
    if old is None:
        return
    if not isinstance(old, dict):
        errors.append(("data.tabletop", f"got {describe(old)} (expected a mapping; now data.benchmark)"))
        return
    new = data.get("benchmark")
    if new is None:
        data["benchmark"] = {"type": "tabletop", **old}
    elif isinstance(new, dict) and new.get("type", "tabletop") == "tabletop":
        data["benchmark"] = deep_merge({"type": "tabletop", **new}, old)
    else:
        errors.append(
            ("data.tabletop", "given beside a data.benchmark of another type; it is data.benchmark now")
        )
        return
    if source not in _MIGRATED:  # a run directory's own config.yaml is not the user's to rename: quietly
        _MIGRATED.add(source)
        run_dir_config = Path(source).name == "config.yaml" and (Path(source).parent / "run.json").is_file()
        log.log(
            logging.DEBUG if run_dir_config else logging.WARNING,
            "%s: data.tabletop is read as data.benchmark: {type: tabletop, ...}; rename it (same keys)",
            source,
        )


def _resolve_data(raw: dict[str, Any], source: str, errors: list[tuple[str, str]]) -> Any:
    """``data:`` with its ``benchmark`` resolved through the registry and ``./`` paths made absolute."""
    data = raw.get("data")
    if not isinstance(data, dict):
        return data
    data = dict(data)
    if "tabletop" in data:
        _migrate_tabletop(data, source, errors)
    if isinstance(data.get("benchmark"), dict):
        failed = len(errors)
        data["benchmark"] = _resolve_section(data, "benchmark", BENCHMARKS, errors, "data.benchmark")
        if len(errors) > failed:  # reported; validate the rest without it
            data.pop("benchmark")
            data.setdefault("dataset", "?")
    return _resolve_paths(data, Path(source).parent)


def _available(registry: Registry[type]) -> str:
    return ", ".join(registry.names()) or "(none registered)"


def _resolve_paths(data: Any, base_dir: Path) -> Any:
    if not isinstance(data, dict):
        return data
    data = dict(data)
    for key in PATH_KEYS:
        if _is_file_relative(data.get(key)):
            data[key] = os.path.abspath(base_dir / data[key])
    return data


def resolve(
    raw: dict[str, Any],
    source: str,
    *,
    methods: Registry[type] = METHODS,
    backbones: Registry[type] = BACKBONES,
) -> ExperimentConfig:
    """Validate one run's raw dict into an :class:`ExperimentConfig`.

    ``backbone.type``, ``method.type`` and ``data.benchmark.type`` pick config classes from the registries
    (an old ``data.tabletop:`` is read as ``data.benchmark: {type: tabletop, ...}``, with a one-line
    notice); those sections are validated by their classes, the rest by :class:`ExperimentConfig` (strict:
    unknown keys and wrong types are errors). ``data.dataset`` and ``data.demo_dataset`` that start with
    ``./`` or ``../`` are made absolute relative to the directory of ``source``; other relative paths are
    left as they are (relative to the current working directory).

    Args:
        raw: Dict without ``base`` and ``grid`` (as :func:`load_raw` + grid expansion leave it).
        source: The experiment file (names the errors; its directory anchors ``./`` paths).
        methods: Method registry (tests inject their own).
        backbones: Backbone registry.

    Raises:
        ConfigValidationError: Every error of the file at once, each as ``file: key.path: message``.
    """
    for key in _LOADER_KEYS:
        if raw.get(key) is not None:
            raise ConfigError(source, key, f"'{key}' must be handled before resolve() (use load_experiment)")
    data = {key: value for key, value in raw.items() if key not in _LOADER_KEYS}
    errors: list[tuple[str, str]] = []
    data["backbone"] = _resolve_section(raw, "backbone", backbones, errors)
    data["method"] = _resolve_section(raw, "method", methods, errors)
    if "data" in data:
        data["data"] = _resolve_data(raw, source, errors)
    try:
        config = ExperimentConfig.model_validate(data)
    except ValidationError as exc:
        errors.extend(translate_validation_error(exc, ExperimentConfig, top_keys=_LOADER_KEYS))
    if errors:
        order = {str(key): i for i, key in enumerate(raw)}
        errors.sort(key=lambda error: order.get(error[0].split(".")[0].split("[")[0], len(order)))
        raise ConfigValidationError(source, errors)
    return config


def _grid_context(name: str, point: dict[str, Any], errors: Sequence[tuple[str, str]]) -> str:
    """Name the grid run in an error message when an error is at (or around) a key the grid sets."""
    if not any(overlaps(path.split("[")[0], key) or not path for path, _ in errors for key in point):
        return ""
    values = ", ".join(f"{key}={value!r}" for key, value in point.items())
    return f" (grid run {name!r}: {values})"


def _check_override_conflicts(grid: Any, overrides: Iterable[str], source: str) -> None:
    """Refuse a ``--set`` key that a grid axis would replace in every run."""
    axes = parse_grid(grid, source)
    for text in overrides:
        key = parse_override(text)[0]
        for axis in axes:
            for grid_key in axis.keys:
                if key == grid_key or key.startswith(grid_key + "."):
                    raise ConfigError(
                        "--set",
                        key,
                        f"grid axis {axis.name!r} of {source} sets {grid_key!r} in every run, which would "
                        f"replace this override; drop the axis with --set grid.{axis.name}=null",
                    )


def load_experiment(
    path: str | Path,
    overrides: Sequence[str] = (),
    *,
    methods: Registry[type] = METHODS,
    backbones: Registry[type] = BACKBONES,
) -> list[Run]:
    """Load an experiment file into its runs: base merge, ``--set`` overrides, grid expansion, validation.

    Args:
        path: The experiment file.
        overrides: ``"dotted.key=value"`` strings, applied before the grid (a grid key may not be overridden,
            but ``grid.<axis>=null`` drops an axis and ``grid=null`` the whole grid).
        methods: Method registry (tests inject their own).
        backbones: Backbone registry.

    Returns:
        One :class:`Run` per grid point (one run without a grid), in grid order.

    Raises:
        ConfigError: The first invalid step; a grid run's validation errors name the run and its point.
    """
    source = str(path)
    raw = apply_overrides(load_raw(path), overrides)
    grid = raw.pop("grid", None)
    _check_override_conflicts(grid, overrides, source)
    runs = []
    for name, point in expand_grid(raw, grid, source):
        point_raw = copy.deepcopy(raw)
        for key, value in point.items():
            set_dotted(point_raw, key, value, source)
        try:
            config = resolve(point_raw, source, methods=methods, backbones=backbones)
        except ConfigValidationError as exc:
            context = _grid_context(name, point, exc.errors)
            if not context:
                raise
            raise ConfigValidationError(source, exc.errors, context) from None
        runs.append(Run(name=name, config=config, point=point, source=source))
    return runs


# --------------------------------------------------------------------------------------- files and runs


def is_partial_base(path: str | Path, root: str | Path | None = None) -> bool:
    """Whether a file is a partial base: its name, or a folder name under ``root``, starts with ``_``.

    Args:
        path: The YAML file.
        root: The directory being searched; without it only the file's own folder name is checked.
    """
    path = Path(path)
    folders = path.relative_to(root).parts[:-1] if root is not None else (path.parent.name,)
    return path.name.startswith("_") or any(folder.startswith("_") for folder in folders)


def _experiment_files(root: Path) -> list[Path]:
    files = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        files += [Path(dirpath) / f for f in sorted(filenames) if f.endswith((".yaml", ".yml"))]
    return files


def _validate_file(path: Path, root: Path | None, **registries: Registry[type]) -> list[Run]:
    if not is_partial_base(path, root):
        return load_experiment(path, **registries)
    if _read_mapping(path).get("base") is not None:
        raise ConfigError(str(path), "base", "a partial base may not have a base itself (one level only)")
    return []


def validate_paths(
    paths: Iterable[str | Path],
    *,
    methods: Registry[type] = METHODS,
    backbones: Registry[type] = BACKBONES,
) -> list[tuple[str, list[Run] | ConfigError]]:
    """Validate experiment files and directories (searched recursively for ``*.yaml``/``*.yml``).

    Hidden folders are skipped. Partial bases (see :func:`is_partial_base`) are only parsed and yield an
    empty run list. An empty directory yields nothing; a missing path yields an error.

    Returns:
        ``(file, runs)`` for each valid file and ``(file, error)`` for each invalid one, in path order.
    """
    results: list[tuple[str, list[Run] | ConfigError]] = []
    for given in paths:
        given = Path(given)
        if given.is_dir():
            files, root = _experiment_files(given), given
        elif given.exists():
            files, root = [given], None
        else:
            results.append((str(given), ConfigError(str(given), "", "no such file or directory")))
            continue
        for path in files:
            try:
                results.append((str(path), _validate_file(path, root, methods=methods, backbones=backbones)))
            except ConfigError as exc:
                results.append((str(path), exc))
    return results


def dump_config(config: ExperimentConfig) -> str:
    """Resolved config as YAML (field order, ``type`` first in its sections) that :func:`resolve` reads."""
    data = config.model_dump(mode="json")
    data["backbone"] = config.backbone.dump()
    data["method"] = config.method.dump()
    if config.data.benchmark is not None:
        data["data"]["benchmark"] = config.data.benchmark.dump()
    return yaml_dump(data)
