"""The strict base model every configuration section derives from."""

from __future__ import annotations

from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict


class StrictModel(BaseModel):
    """A frozen pydantic model that rejects unknown keys and does not coerce types.

    Strict mode means ``"10"`` is not accepted for an ``int`` and ``1`` is not accepted for a ``bool``; an
    ``int`` is accepted for a ``float``. Use ``list[...]`` rather than tuples and ``str`` rather than
    ``Path`` for fields that come from YAML.
    """

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, validate_default=True)


class RegisteredConfig(StrictModel):
    """Base of configs selected by ``type:`` from a registry (methods, backbones).

    ``registry_name`` is set by :meth:`framework.core.registry.Registry.add`; ``type`` must equal it.
    """

    registry_name: ClassVar[str] = ""
    type: str  # registry key that selected this config class

    def dump(self) -> dict[str, Any]:
        """Plain-dict form (YAML-safe) with ``type`` first."""
        data = self.model_dump(mode="json")
        return {"type": data.pop("type"), **data}
