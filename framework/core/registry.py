"""One small generic registry for methods, backbones and benchmarks.

The registered unit is a config class (a pydantic model with a ``build`` method); its registry key is
the ``type:`` value of experiment files. Built-in entries register themselves when their module is
imported (``methods/__init__.py`` and ``framework/benchmarks/__init__.py`` import them explicitly);
third-party packages declare an entry point in the group ``dcvla.methods`` (or ``dcvla.benchmarks``) whose
target module registers on import.
"""

from __future__ import annotations

import contextlib
import fnmatch
import importlib
import importlib.metadata
import logging
from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

from framework.core.errors import DcvlaError, InvalidInputError, did_you_mean

T = TypeVar("T", bound=type)

log = logging.getLogger(__name__)


class RegistryError(InvalidInputError):
    """An unknown or duplicate registry name."""


class PluginLoadError(DcvlaError):
    """A third-party plugin declared through an entry point failed to import."""


class Registry(Generic[T]):
    """Maps names to registered classes.

    Args:
        kind: Human-readable kind used in messages ("method", "backbone", ...).
        entry_point_group: Entry-point group scanned for third-party registrations, or None.
        builtin_modules: Modules imported before the first lookup so that built-ins are registered.
    """

    def __init__(
        self, kind: str, entry_point_group: str | None = None, builtin_modules: tuple[str, ...] = ()
    ) -> None:
        self.kind = kind
        self.entry_point_group = entry_point_group
        self._builtin_modules = builtin_modules
        self._entries: dict[str, T] = {}
        self._origins: dict[str, str] = {}
        self._loaded = False

    def register(self, name: str) -> Callable[[T], T]:
        """Class decorator registering ``cls`` under ``name``; a duplicate name raises."""

        def decorator(cls: T) -> T:
            self.add(name, cls)
            return cls

        return decorator

    def add(self, name: str, cls: T) -> None:
        """Register ``cls`` under ``name``; a duplicate name raises :class:`RegistryError`."""
        if not name or not name.replace("_", "").replace("-", "").replace(".", "").isalnum():
            raise RegistryError(f"invalid {self.kind} name {name!r}: use letters, digits, '_', '-', '.'")
        origin = f"{cls.__module__}.{cls.__qualname__}"
        if name in self._entries:
            if self._origins[name] == origin and self._entries[name] is cls:
                return
            raise RegistryError(
                f"duplicate {self.kind} name {name!r}: already registered by {self._origins[name]}, "
                f"registering {origin} again"
            )
        # Let the config know its own key (used as the `type:` value when a config is dumped).
        if hasattr(cls, "registry_name"):
            with contextlib.suppress(AttributeError, TypeError):
                cls.registry_name = name  # type: ignore[attr-defined]
        self._entries[name] = cls
        self._origins[name] = origin

    def get(self, name: str) -> T:
        """Return the class registered under ``name``.

        Raises:
            RegistryError: Unknown name; the message lists the available names and the closest match.
        """
        self.load_plugins()
        if name not in self._entries:
            available = ", ".join(sorted(self._entries)) or "(none)"
            raise RegistryError(
                f"unknown {self.kind} {name!r}{did_you_mean(name, self._entries)}; available: {available}"
            )
        return self._entries[name]

    def names(self, pattern: str = "*") -> list[str]:
        """Sorted registered names matching an fnmatch ``pattern``."""
        self.load_plugins()
        return sorted(n for n in self._entries if fnmatch.fnmatch(n, pattern))

    def origin(self, name: str) -> str:
        """The ``module.Class`` that registered ``name``."""
        self.get(name)
        return self._origins[name]

    def __contains__(self, name: object) -> bool:
        self.load_plugins()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def load_plugins(self) -> None:
        """Import built-in modules and every entry point of the group (once)."""
        if self._loaded:
            return
        self._loaded = True
        for module in self._builtin_modules:
            importlib.import_module(module)
        if self.entry_point_group is None:
            return
        for entry_point in importlib.metadata.entry_points(group=self.entry_point_group):
            try:
                obj = entry_point.load()
            except Exception as exc:
                raise PluginLoadError(
                    f"{self.kind} plugin {entry_point.name!r} ({entry_point.value}) from entry-point group "
                    f"{self.entry_point_group!r} failed to import: {type(exc).__name__}: {exc}"
                ) from exc
            # An entry point may name a module (registration on import) or a config class.
            if isinstance(obj, type) and entry_point.name not in self._entries:
                self.add(entry_point.name, obj)  # type: ignore[arg-type]


METHODS: Registry[type] = Registry("method", entry_point_group="dcvla.methods", builtin_modules=("methods",))
BACKBONES: Registry[type] = Registry("backbone", builtin_modules=("backbones",))
BENCHMARKS: Registry[type] = Registry(
    "benchmark", entry_point_group="dcvla.benchmarks", builtin_modules=("framework.benchmarks",)
)
