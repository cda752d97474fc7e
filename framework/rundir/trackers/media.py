"""Video helpers of the trackers: frames read from a file, frames as an animated GIF."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from framework.core.errors import InvalidInputError


def read_video(path: Path) -> np.ndarray:
    """The frames of the video file ``path``, uint8 ``(T, H, W, 3)``."""
    import av

    with av.open(str(path)) as container:
        frames = [frame.to_ndarray(format="rgb24") for frame in container.decode(video=0)]
    if not frames:
        raise InvalidInputError(f"{path}: the video has no frames")
    return np.stack(frames)


def gif_bytes(frames: np.ndarray, fps: int) -> bytes:
    """``frames`` uint8 ``(T, H, W, 3)`` as an endlessly looping animated GIF played at ``fps``."""
    from PIL import Image

    images = [Image.fromarray(np.ascontiguousarray(frame)) for frame in frames]
    buffer = io.BytesIO()
    duration = max(1, round(1000 / fps))  # milliseconds per frame
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0)
    return buffer.getvalue()


def video_frames(tag: str, video: Path | np.ndarray) -> np.ndarray:
    """The frames of ``video`` (a file, or frames already), checked to be uint8 ``(T, H, W, 3)``.

    Raises:
        InvalidInputError: Not ``(T, H, W, 3)`` with ``T >= 1`` (the message names ``tag``).
    """
    frames = read_video(video) if isinstance(video, Path) else np.asarray(video)
    if frames.ndim != 4 or frames.shape[-1] != 3 or not len(frames) or frames.dtype != np.uint8:
        raise InvalidInputError(
            f"{tag}: expected uint8 video frames (T, H, W, 3), got {frames.dtype} of shape {frames.shape}"
        )
    return frames
