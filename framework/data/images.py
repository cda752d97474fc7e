"""PNG encoding and decoding of single images with PyAV (no PIL needed).

LeRobot v3.0 datasets written with ``use_videos=False`` store each camera frame in the data parquet as a
struct ``{bytes: binary, path: string}`` whose bytes are a PNG file. PyAV (already a dependency for
mp4) decodes PNG through FFmpeg's ``png_pipe`` demuxer and encodes it with the ``png`` codec.
"""

from __future__ import annotations

import io

import av
import numpy as np

from framework.core.errors import DatasetError

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def decode_image(data: bytes, source: object = "<image>") -> np.ndarray:
    """Decode one PNG (or JPEG) image to RGB.

    Args:
        data: The encoded file contents.
        source: What to name in the error message (file, episode, frame).

    Returns:
        uint8 array (H, W, 3), RGB.

    Raises:
        DatasetError: The bytes are empty or not a decodable image.
    """
    if not data:
        raise DatasetError(source, "image bytes are empty (expected a PNG file)")
    fmt = "png_pipe" if data[:8] == _PNG_MAGIC else "image2pipe"
    try:
        with av.open(io.BytesIO(data), format=fmt) as container:
            frame = next(container.decode(video=0))
            return frame.to_ndarray(format="rgb24")
    except (av.error.FFmpegError, StopIteration, ValueError) as exc:
        raise DatasetError(source, f"cannot decode image bytes as PNG/JPEG: {exc}") from exc


def encode_png(image: np.ndarray) -> bytes:
    """Encode one RGB image losslessly as PNG.

    Args:
        image: uint8 array (H, W, 3).

    Returns:
        The PNG file contents.
    """
    image = np.ascontiguousarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected a uint8 (H, W, 3) image, got {image.dtype} {image.shape}")
    codec = av.CodecContext.create("png", "w")
    codec.width = image.shape[1]
    codec.height = image.shape[0]
    codec.pix_fmt = "rgb24"
    frame = av.VideoFrame.from_ndarray(image, format="rgb24")
    packets = [*codec.encode(frame), *codec.encode(None)]
    return b"".join(bytes(packet) for packet in packets)
