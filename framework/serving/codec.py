"""msgpack with numpy arrays, in the wire format of openpi's ``openpi_client.msgpack_numpy``.

An array travels as a msgpack map with binary (bytes) keys::

    {b"__ndarray__": True, b"data": <raw C-order bytes>, b"dtype": "<f4", b"shape": [16, 7]}

and a numpy scalar as ``{b"__npgeneric__": True, b"data": <Python value>, b"dtype": "<i8"}``. ``dtype`` is
numpy's ``dtype.str`` (byte order, kind, item size). Object, void and complex arrays are refused, so
decoding never runs code (no pickle). Everything else is plain msgpack (str keys and values as msgpack str).
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

_ARRAY, _SCALAR = b"__ndarray__", b"__npgeneric__"
_REFUSED_KINDS = ("V", "O", "c")  # void, object, complex: as openpi


class CodecError(ValueError):
    """A message is not msgpack, or holds a malformed or unsupported numpy array."""


def _encode(obj: Any) -> Any:
    if isinstance(obj, np.ndarray | np.generic) and obj.dtype.kind in _REFUSED_KINDS:
        raise CodecError(f"cannot send a numpy {obj.dtype} value (object, void and complex are refused)")
    if isinstance(obj, np.ndarray):
        return {_ARRAY: True, b"data": obj.tobytes(), b"dtype": obj.dtype.str, b"shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        return {_SCALAR: True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise TypeError(f"cannot pack a {type(obj).__name__}")


def _field(obj: dict, name: bytes) -> Any:
    """``obj[name]``, also under the str key (a client that packs str keys)."""
    return obj[name] if name in obj else obj[name.decode()]


def _decode(obj: dict) -> Any:
    is_array = _ARRAY in obj or _ARRAY.decode() in obj
    is_scalar = _SCALAR in obj or _SCALAR.decode() in obj
    if not (is_array or is_scalar):
        return obj
    try:
        dtype = np.dtype(_field(obj, b"dtype"))
        if dtype.kind in _REFUSED_KINDS:
            raise CodecError(f"numpy dtype {dtype} is refused (object, void and complex)")
        if is_scalar:
            return dtype.type(_field(obj, b"data"))
        shape = tuple(int(n) for n in _field(obj, b"shape"))
        data = _field(obj, b"data")
        if not isinstance(data, bytes):
            raise CodecError(f"array data must be msgpack bin, got {type(data).__name__}")
        expected = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if len(data) != expected:
            raise CodecError(f"array of {dtype} {shape} needs {expected} bytes, got {len(data)}")
        return np.frombuffer(data, dtype=dtype).reshape(shape).copy()
    except CodecError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise CodecError(f"malformed numpy array in message: {exc!r}") from exc


def packb(obj: Any) -> bytes:
    """Serialize ``obj`` (dicts, lists, str, numbers, None, numpy arrays and scalars) to msgpack bytes."""
    return msgpack.packb(obj, default=_encode, use_bin_type=True)


def unpackb(data: bytes) -> Any:
    """Deserialize msgpack bytes; numpy maps become (writable) arrays and scalars.

    Raises:
        CodecError: Not msgpack, trailing bytes, or a malformed/refused array.
    """
    try:
        return msgpack.unpackb(data, object_hook=_decode, raw=False)
    except CodecError:
        raise
    except Exception as exc:  # msgpack raises ExtraData, FormatError, StackError, ValueError, ...
        detail = f": {exc}" if str(exc) else ""
        raise CodecError(f"not a msgpack message ({type(exc).__name__}{detail})") from exc
