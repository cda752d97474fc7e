"""The ``no_demo`` method: contributes nothing, so the policy is the plain backbone."""

from __future__ import annotations

from typing import Any

from framework.core import HookInputs, Method
from methods.no_demo.config import NoDemoConfig


class NoDemoMethod(Method):
    """GR00T N1.5 backbone (no demonstrations): no video tokens, no query tokens, no auxiliary loss."""

    config_class = NoDemoConfig

    def hook_inputs(self, batch: dict[str, Any], training: bool) -> HookInputs:
        """No tokens: the VLM sees image and language tokens only."""
        return HookInputs()
