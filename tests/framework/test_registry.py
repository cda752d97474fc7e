from typing import Literal

import pytest

from framework.core.config import RegisteredConfig
from framework.core.registry import METHODS, Registry, RegistryError


def _config(name: str) -> type[RegisteredConfig]:
    return type(
        f"Cfg_{name}", (RegisteredConfig,), {"__annotations__": {"type": Literal[name]}, "type": name}
    )


def test_register_and_get() -> None:
    registry: Registry[type] = Registry("thing")
    cls = _config("alpha")
    registry.add("alpha", cls)
    assert registry.get("alpha") is cls
    assert registry.names() == ["alpha"]
    assert "alpha" in registry


def test_duplicate_name_raises() -> None:
    registry: Registry[type] = Registry("thing")
    registry.add("alpha", _config("alpha"))
    with pytest.raises(RegistryError, match="duplicate thing name 'alpha'"):
        registry.add("alpha", _config("alpha2"))


def test_unknown_name_lists_available_and_closest() -> None:
    registry: Registry[type] = Registry("thing")
    registry.add("seetraceact", _config("seetraceact"))
    registry.add("vid2robot", _config("vid2robot"))
    with pytest.raises(RegistryError) as info:
        registry.get("seetracact")
    message = str(info.value)
    assert "did you mean 'seetraceact'" in message
    assert "available: seetraceact, vid2robot" in message


def test_pattern_listing() -> None:
    registry: Registry[type] = Registry("thing")
    for name in ("vid2robot", "vivla", "uniskill"):
        registry.add(name, _config(name))
    assert registry.names("vi*") == ["vid2robot", "vivla"]


def test_builtin_methods_registered_by_import() -> None:
    assert "no_demo" in METHODS.names()
    assert METHODS.origin("no_demo") == "methods.no_demo.config.NoDemoConfig"
