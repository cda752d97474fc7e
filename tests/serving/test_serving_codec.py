"""The msgpack-numpy codec: openpi's wire format, and refusal of anything unsafe or malformed."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from framework.serving.codec import CodecError, packb, unpackb


def test_arrays_travel_in_openpis_format() -> None:
    x = np.arange(6, dtype=np.float32).reshape(2, 3)
    wire = msgpack.unpackb(packb({"actions": x, "t": np.int64(3)}), raw=False)
    assert wire["actions"] == {b"__ndarray__": True, b"data": x.tobytes(), b"dtype": "<f4", b"shape": [2, 3]}
    assert wire["t"] == {b"__npgeneric__": True, b"data": 3, b"dtype": "<i8"}


def test_round_trip_keeps_dtype_shape_and_values() -> None:
    message = {
        "images": {"front": np.random.default_rng(0).integers(0, 255, (4, 5, 3), dtype=np.uint8)},
        "state": np.linspace(0, 1, 8),
        "empty": np.zeros((0, 3), np.int16),
        "view": np.arange(12).reshape(3, 4)[:, ::2],  # non-contiguous: sent in C order
        "prompt": "stack the cups",
        "seed": np.int32(7),
        "none": None,
    }
    back = unpackb(packb(message))
    for key in ("state", "empty", "view"):
        np.testing.assert_array_equal(back[key], message[key])
        assert back[key].dtype == message[key].dtype
    np.testing.assert_array_equal(back["images"]["front"], message["images"]["front"])
    assert back["images"]["front"].flags.writeable
    assert back["prompt"] == "stack the cups" and back["seed"] == 7 and back["seed"].dtype == np.int32
    assert back["none"] is None


@pytest.mark.parametrize(
    ("wire", "expected"),
    [
        (b"\xc1", "not a msgpack message"),
        (msgpack.packb({"a": 1}) + b"\x00", "not a msgpack message"),
        (
            msgpack.packb({b"__ndarray__": True, b"data": b"abc", b"dtype": "<f4", b"shape": [2]}),
            "needs 8 bytes, got 3",
        ),
        (
            msgpack.packb({b"__ndarray__": True, b"data": b"12345678", b"dtype": "|O", b"shape": [1]}),
            "refused",
        ),
        (msgpack.packb({b"__ndarray__": True, b"data": b"", b"dtype": "nope", b"shape": [0]}), "malformed"),
        (msgpack.packb({b"__ndarray__": True, b"dtype": "<f4", b"shape": [0]}), "malformed"),
    ],
    ids=["not-msgpack", "trailing-bytes", "short-buffer", "object-dtype", "bad-dtype", "no-data"],
)
def test_malformed_messages_raise_codec_errors(wire: bytes, expected: str) -> None:
    with pytest.raises(CodecError, match=expected):
        unpackb(wire)


def test_object_arrays_are_not_sent() -> None:
    with pytest.raises(CodecError, match="refused"):
        packb({"x": np.array([object()])})
