"""Rollout videos of evaluation episodes.

The demo (looped at its own frame rate) beside the policy's views, the outcome written on every frame, and
the method's predicted 2-D traces (when it predicts any) drawn on the static views.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

MIN_PANEL = 128  # panels are upscaled to at least this side so the text stays legible
BANNER = 20  # pixels of the outcome strip under the panels
GREEN, RED, WHITE = (40, 200, 60), (220, 50, 50), (255, 255, 255)


def _panel(image: np.ndarray, side: int, label: str) -> np.ndarray:
    import cv2

    out = cv2.resize(
        image,
        (side, side),
        interpolation=cv2.INTER_NEAREST if side % image.shape[0] == 0 else cv2.INTER_LINEAR,
    )
    cv2.putText(out, label, (3, 11), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 2, cv2.LINE_AA)  # outline
    cv2.putText(out, label, (3, 11), cv2.FONT_HERSHEY_SIMPLEX, 0.35, WHITE, 1, cv2.LINE_AA)
    return out


def _draw_trace(panel: np.ndarray, points: np.ndarray) -> None:
    """Draw ``(N, 2)`` normalized ``(u, v)`` points (NaN: not visible) as a polyline, near to far."""
    import cv2

    side = panel.shape[0]
    pixels = [
        None if np.isnan(p).any() else (round(p[0] * side - 0.5), round(p[1] * side - 0.5)) for p in points
    ]
    for n, (a, b) in enumerate(itertools.pairwise(pixels)):
        if a is not None and b is not None:
            cv2.line(panel, a, b, (255, 220 - 40 * n, 0), 1, cv2.LINE_AA)
    for n, p in enumerate(pixels):
        if p is not None:
            cv2.circle(panel, p, 3, (255, max(0, 220 - 40 * n), 0), -1, cv2.LINE_AA)


def compose_frames(
    frames: np.ndarray,
    cameras: Sequence[str],
    demo: np.ndarray | None,
    traces: Sequence[tuple[int, dict[str, np.ndarray]]],
    success: bool,
    failure: str | None,
) -> np.ndarray:
    """The video frames of one episode.

    Args:
        frames: ``(T, V, H, W, 3)`` uint8 policy views per step.
        cameras: The V camera names.
        demo: ``(L, h, w, 3)`` uint8 demo frames (None: no demo panel).
        traces: ``(first step, {camera: (N, 2)})`` of each planned chunk, in step order.
        success: The episode's outcome.
        failure: Its failure (None on success).

    Returns:
        ``(T, side + BANNER, side * (V + 1 or V), 3)`` uint8 with even height and width.
    """
    import cv2

    side = max(MIN_PANEL, frames.shape[2])
    side += side % 2
    outcome = "SUCCESS" if success else f"FAILURE: {failure}"
    color = GREEN if success else RED
    out = []
    current: dict[str, np.ndarray] = {}
    pending = list(traces)
    for t, views in enumerate(frames):
        while pending and pending[0][0] <= t:
            current = pending.pop(0)[1]
        panels = [] if demo is None else [_panel(demo[t % len(demo)], side, "demo")]
        for camera, view in zip(cameras, views, strict=True):
            panel = _panel(view, side, camera)
            if camera in current:
                _draw_trace(panel, current[camera])
            panels.append(panel)
        row = np.concatenate(panels, axis=1)
        banner = np.zeros((BANNER, row.shape[1], 3), np.uint8)
        cv2.putText(
            banner, f"t={t}  {outcome}"[:80], (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, color, 1, cv2.LINE_AA
        )
        out.append(np.concatenate([row, banner], axis=0))
    return np.stack(out)


def write_video(path: Path, frames: np.ndarray, fps: int) -> Path:
    """Encode ``frames`` ``(T, H, W, 3)`` to an h264 mp4 at ``path``, atomically."""
    from framework.core.atomic import atomic_write_file
    from framework.data.video import encode_video

    atomic_write_file(path, lambda tmp: encode_video(tmp, frames, fps, codec="h264"))
    return path
