"""Camera images as the policy saw them in training.

Camera images must be ``(H, W, 3)`` uint8. An image of the training size is used as sent; one of another
size but the same aspect ratio (within 1 %) is resized to the training size with the training resize
(bilinear, antialiased: :func:`framework.data.demos.resize_frames`); any other shape is rejected, since
squashing it would show the policy a distorted scene (crop or pad it on the client, e.g. with
``openpi_client.image_tools.resize_with_pad``). Demo videos go through training's demo processor
(:attr:`framework.serving.spec.ServingSpec.demo_processor`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from framework.data.demos import resize_frames
from framework.serving.spec import ProtocolError

ASPECT_TOLERANCE = 0.01  # relative aspect-ratio difference still resized rather than rejected


def fit_image(image: Any, size: tuple[int, int], field: str) -> np.ndarray:
    """One camera view, checked and brought to the training size.

    Args:
        image: ``(h, w, 3)`` uint8 array as sent.
        size: ``(H, W)`` training size.
        field: Request field named in errors.

    Returns:
        ``(3, H, W)`` uint8.

    Raises:
        ProtocolError: Not a uint8 ``(h, w, 3)`` array, or another aspect ratio than ``H / W``.
    """
    expected = f"a ({size[0]}, {size[1]}, 3) uint8 image"
    if not isinstance(image, np.ndarray):
        raise ProtocolError(field, f"expected {expected}, got a {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ProtocolError(field, f"expected {expected}, got dtype {image.dtype}")
    if image.ndim != 3 or image.shape[-1] != 3 or min(image.shape) < 1:
        hint = " (channels first? send (H, W, 3))" if image.ndim == 3 and image.shape[0] == 3 else ""
        raise ProtocolError(field, f"expected {expected}, got shape {image.shape}{hint}")
    h, w = image.shape[:2]
    if (h, w) == tuple(size):
        return np.ascontiguousarray(image.transpose(2, 0, 1))
    if abs((h / w) / (size[0] / size[1]) - 1) > ASPECT_TOLERANCE:
        raise ProtocolError(
            field,
            f"expected {expected} (or any size of the same aspect ratio, resized), got {h}x{w}; "
            "crop or pad it to that aspect ratio on the client",
        )
    return resize_frames(image[None], size)[0].numpy()
