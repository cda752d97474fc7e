"""Validation messages: a pydantic ``ValidationError`` as ``(dotted.key.path, message)`` pairs.

Every strict config of dcvla (experiment files, MCAP map files, plugin configs) reports its problems the
same way: one line per problem, naming the file, the key path and what was expected, in words rather
than pydantic's error codes. :class:`ConfigValidationError` carries them; :func:`translate_validation_error`
makes them.
"""

from __future__ import annotations

import types
from collections.abc import Sequence
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError

from framework.core.errors import ConfigError, did_you_mean

_UNKNOWN = object()  # annotation of a location outside the schema


def describe(value: Any) -> str:
    """Short ``"<yaml type> <value>"`` description of a value for error messages, e.g. ``"str 'ten'"``."""
    if value is None:
        return "null"
    kind = {dict: "mapping", list: "list", str: "str", bool: "bool", int: "int", float: "float"}.get(
        type(value), type(value).__name__
    )
    text = repr(value)
    return f"{kind} {text if len(text) <= 60 else text[:57] + '...'}"


class ConfigValidationError(ConfigError):
    """One or more validation errors of one experiment file (or grid run), reported together.

    Args:
        source: The experiment file.
        errors: ``(dotted.key.path, message)`` pairs; the path is ``""`` for the whole file.
        context: Appended to the summary, e.g. which grid run failed.
    """

    def __init__(self, source: str, errors: Sequence[tuple[str, str]], context: str = "") -> None:
        self.errors = tuple(errors)
        self.context = context
        if len(self.errors) == 1:
            key_path, message = self.errors[0]
            super().__init__(source, key_path, message + context)
            return
        lines = "\n".join(
            f"  {source}: {path}: {msg}" if path else f"  {source}: {msg}" for path, msg in errors
        )
        super().__init__(source, "", f"{len(self.errors)} errors{context}:\n{lines}")


def _is_union(annotation: Any) -> bool:
    return get_origin(annotation) in (Union, types.UnionType)


def _model_of(annotation: Any) -> type[BaseModel] | None:
    """The pydantic model of an annotation (itself, or the model member of an Optional/Union)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if _is_union(annotation) or get_origin(annotation) is Annotated:
        return next(filter(None, (_model_of(arg) for arg in get_args(annotation))), None)
    return None


def _item_type(annotation: Any) -> Any:
    if _is_union(annotation):
        members = [arg for arg in get_args(annotation) if get_origin(arg) in (list, tuple, set)]
        annotation = members[0] if members else annotation
    args = get_args(annotation)
    return args[0] if get_origin(annotation) in (list, tuple, set) and args else _UNKNOWN


def _walk(model: type[BaseModel], loc: Sequence[str | int]) -> tuple[list[str], Any]:
    """Map a pydantic error location to dotted-path parts and the annotation found there."""
    annotation: Any = model
    parts: list[str] = []
    for part in loc:
        owner = _model_of(annotation)
        if isinstance(part, str) and owner is not None and part in owner.model_fields:
            annotation = owner.model_fields[part].annotation
            parts.append(part)
        elif isinstance(part, int):
            annotation = _item_type(annotation)
            if parts:
                parts[-1] += f"[{part}]"
            else:
                parts.append(f"[{part}]")
        elif _is_union(annotation):
            continue  # the tag of the union member that failed; the path stays at the field
        elif get_origin(annotation) is dict:
            annotation = get_args(annotation)[1] if get_args(annotation) else _UNKNOWN
            parts.append(str(part))
        else:
            annotation = _UNKNOWN
            parts.append(str(part))
    return parts, annotation


def _type_name(annotation: Any) -> str:
    origin, args = get_origin(annotation), get_args(annotation)
    if annotation is None or annotation is type(None):
        return "null"
    if origin is Literal:
        return " or ".join(repr(arg) for arg in args)
    if _is_union(annotation):
        return " or ".join(_type_name(arg) for arg in args)
    if origin is Annotated:
        return _type_name(args[0])
    if origin in (list, tuple, set):
        return f"list of {_type_name(args[0])}" if args else "list"
    if origin is dict or _model_of(annotation) is not None:
        return "mapping"
    names = {bool: "bool (true/false)", int: "int", float: "float", str: "str"}
    return names.get(annotation, getattr(annotation, "__name__", str(annotation)))


def _is_type_error(error_type: str) -> bool:
    return error_type.endswith(("_type", "_parsing")) or error_type in {
        "int_from_float",
        "none_required",
        "is_instance_of",
    }


def _message(error: dict[str, Any], annotation: Any) -> str:
    error_type, message, value = error["type"], error["msg"], error.get("input")
    expected = None if annotation is _UNKNOWN else _type_name(annotation)
    if error_type == "missing":
        return "required key missing" + (f" (expected {expected})" if expected else "")
    if error_type in ("literal_error", "enum"):
        expected = error.get("ctx", {}).get("expected", expected)
        return f"invalid value (expected {expected}, got {describe(value)})"
    if _is_type_error(error_type):
        return f"wrong type (expected {expected or message}, got {describe(value)})"
    if error_type in ("value_error", "assertion_error"):
        return message.split(", ", 1)[-1]
    if message.startswith("Input "):
        message = "value " + message[len("Input ") :]
    return f"{message} (got {describe(value)})"


def _unknown_key_message(
    model: type[BaseModel], loc: Sequence[str | int], top_keys: Sequence[str]
) -> tuple[list[str], str]:
    parts, annotation = _walk(model, loc[:-1])
    owner = _model_of(annotation)
    names = list(owner.model_fields) if owner is not None else []
    if not parts:
        names += top_keys
    key = str(loc[-1])
    hint = did_you_mean(key, names)
    valid = "" if hint or not names else f"; valid keys: {', '.join(names)}"
    return [*parts, key], f"unknown key {key!r}{hint}{valid}"


def translate_validation_error(
    exc: ValidationError, model: type[BaseModel], prefix: str = "", top_keys: Sequence[str] = ()
) -> list[tuple[str, str]]:
    """Turn a pydantic error into ``(dotted.key.path, message)`` pairs, with "did you mean" for unknown keys.

    Args:
        exc: The error raised by ``model.model_validate``.
        model: The model that was validated (paths are walked through its fields for expected types).
        prefix: Dotted path of ``model`` inside the experiment (e.g. ``"method"``).
        top_keys: Keys valid at the top level besides ``model``'s fields (named by "valid keys" hints), e.g.
            an experiment file's ``base`` and ``grid``.
    """
    errors: list[tuple[str, str]] = []
    for error in exc.errors(include_url=False):
        if error["type"] == "extra_forbidden" and error["loc"]:
            parts, message = _unknown_key_message(model, error["loc"], top_keys)
        else:
            parts, annotation = _walk(model, error["loc"])
            message = _message(error, annotation)
        path = ".".join([prefix, *parts] if prefix else parts)
        if (path, message) not in errors:
            errors.append((path, message))
    return errors


# -------------------------------------------------------------------------------------------- resolution
