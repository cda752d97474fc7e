"""The strict base model every configuration section derives from."""

from __future__ import annotations

from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, model_validator


class StrictModel(BaseModel):
    """A frozen pydantic model that rejects unknown keys and does not coerce types.

    Strict mode means ``"10"`` is not accepted for an ``int`` and ``1`` is not accepted for a ``bool``; an
    ``int`` is accepted for a ``float``. Use ``list[...]`` rather than tuples and ``str`` rather than
    ``Path`` for fields that come from YAML.
    """

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, validate_default=True)


class RegisteredConfig(StrictModel):
    """Base of configs selected by ``type:`` from a registry (methods, backbones, benchmarks).

    The registry key is written once, in ``@REGISTRY.register("<name>")``:
    :meth:`framework.core.registry.Registry.add` sets ``registry_name``, and ``type`` defaults to it (a
    ``type`` that differs is an error). A config class registered nowhere must be given its ``type``.
    """

    registry_name: ClassVar[str] = ""
    type: str  # registry key that selected this config class (default: the key it is registered under)

    @model_validator(mode="before")
    @classmethod
    def _type_is_the_registry_key(cls, data: Any) -> Any:
        if not isinstance(data, dict) or not cls.registry_name:
            return data
        given = data.get("type", cls.registry_name)
        if given != cls.registry_name:
            raise ValueError(
                f"type: {given!r} does not select {cls.__name__} (registered as {cls.registry_name!r})"
            )
        return {**data, "type": cls.registry_name}

    def dump(self) -> dict[str, Any]:
        """Plain-dict form (YAML-safe) with ``type`` first."""
        data = self.model_dump(mode="json")
        return {"type": data.pop("type"), **data}
