"""Built-in method plugins, registered by explicit import (third-party ones use the ``dcvla.methods`` entry points)."""

from methods import no_demo

__all__ = ["no_demo"]
