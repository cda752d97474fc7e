"""framework.core: the plugin author's import surface resolves every name it lists, and stays light."""

from __future__ import annotations

import subprocess
import sys

import pytest

import framework.core as core
from tests.helpers import REPO


def test_every_exported_name_resolves_to_its_module() -> None:
    assert sorted(core.__all__) == sorted(name for names in core._EXPORTS.values() for name in names)
    for module, names in core._EXPORTS.items():
        for name in names:
            value = getattr(core, name)
            assert getattr(__import__(f"framework.core.{module}", fromlist=[name]), name) is value
    assert core.Method.__module__ == "framework.core.method" and core.METHODS.kind == "method"


def test_an_unknown_name_lists_the_exports() -> None:
    with pytest.raises(AttributeError, match=r"no attribute 'Methd'; it exports .*\bMethod\b"):
        core.Methd  # noqa: B018


def test_importing_the_core_loads_no_torch() -> None:
    code = "import sys; from framework.core import METHODS, StrictModel; print('torch' in sys.modules)"
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == "False"


def test_the_plugin_guide_imports_only_the_public_surface() -> None:
    """docs/plugins.md's code imports framework names from framework.core only, and each one exists there."""
    import re

    text = (REPO / "docs" / "plugins.md").read_text()
    code = "\n".join(re.findall(r"```python\n(.*?)```", text, flags=re.S))
    imports = re.findall(r"^\s*from (framework[.\w]*) import (.+)$", code, flags=re.M)
    assert imports, "the guide shows no framework import"
    for module, names in imports:
        assert module == "framework.core", f"docs/plugins.md imports from {module}"
        for name in (n.strip() for n in names.split(",")):
            assert name in core.__all__, (
                f"docs/plugins.md imports {name}, which framework.core does not export"
            )


def test_the_registry_key_is_written_once_and_is_the_config_type() -> None:
    from pydantic import ValidationError

    from framework.core import RegisteredConfig, Registry
    from methods.no_demo.config import NoDemoConfig

    registry = Registry("thing")

    @registry.register("widget")
    class WidgetConfig(RegisteredConfig):
        size: int = 1  # a field

    assert WidgetConfig().type == "widget"
    assert WidgetConfig.model_validate({"size": 2}).dump() == {"type": "widget", "size": 2}
    with pytest.raises(
        ValidationError, match=r"'gadget' does not select WidgetConfig \(registered as 'widget'\)"
    ):
        WidgetConfig.model_validate({"type": "gadget"})
    assert NoDemoConfig().type == "no_demo"  # the built-in configs carry no second copy of their key


def test_a_method_whose_auxiliary_losses_cannot_take_the_shard_is_refused_at_definition() -> None:
    class ToyConfig(core.MethodConfig):
        pass

    with pytest.raises(TypeError, match=r"OldStyle.auxiliary_losses must accept `shard`"):

        class OldStyle(core.Method):
            config_class = ToyConfig

            def hook_inputs(self, batch, training):
                return core.HookInputs()

            def auxiliary_losses(self, batch, vl, hooks):
                return {}

    class NewStyle(core.Method):  # the seam's signature, or **kwargs, is accepted
        config_class = ToyConfig

        def hook_inputs(self, batch, training):
            return core.HookInputs()

        def auxiliary_losses(self, batch, vl, hooks, shard=core.WHOLE_BATCH):
            return {}

    assert NewStyle.auxiliary_losses is not core.Method.auxiliary_losses
