"""Config of the ``no_demo`` method."""

from __future__ import annotations

from typing import TYPE_CHECKING

from framework.core import METHODS, MethodConfig

if TYPE_CHECKING:
    from backbones.gr00t_n15.model import Gr00tN15
    from methods.no_demo.method import NoDemoMethod


@METHODS.register("no_demo")
class NoDemoConfig(MethodConfig):
    """The backbone alone: image + language tokens in, action chunks out; no demo, no hooks used.

    It has no hyperparameters of its own: everything that matters is in ``backbone`` and ``train``.
    """

    def build(self, backbone: Gr00tN15) -> NoDemoMethod:
        """Create the (parameter-free) method."""
        from methods.no_demo.method import NoDemoMethod

        return NoDemoMethod(self, backbone)
