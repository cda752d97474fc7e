"""Shared helpers of the data tests: where the lerobot fixtures are and what they contain."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

FIXTURES = Path(__file__).resolve().parents[2].parent / "shared" / "fixtures"
LENGTHS = (12, 20, 7)  # episode lengths of the lerobot fixtures
TASKS = ("press the red button", "stack the blue block on the green block")
AGENT_RGB = ((255, 0, 0), (0, 255, 0), (0, 0, 255))  # per episode
WRIST_RGB = ((0, 255, 255), (255, 0, 255), (255, 255, 0))


def fixture_root(kind: str) -> Path:
    root = FIXTURES / f"lerobot_v30_{kind}"
    if not (root / "meta" / "info.json").is_file():
        pytest.skip(f"lerobot fixture {root} is absent (expected shared/fixtures next to the repository)")
    return root


def expected_state(ep: int, f: int) -> np.ndarray:
    return np.array([ep * 100 + f + i / 10 for i in range(9)], dtype=np.float64).astype(np.float32)


def expected_action(ep: int, f: int) -> np.ndarray:
    return np.array([-(ep * 100 + f) - i / 10 for i in range(7)], dtype=np.float64).astype(np.float32)


def expected_frame(key: str, ep: int, f: int) -> np.ndarray:
    img = np.zeros((64, 64, 3), np.uint8)
    if key.endswith("agentview"):
        x, y, rgb = 2 * f, 24, AGENT_RGB[ep]
    else:
        x, y, rgb = 40, 2 * f, WRIST_RGB[ep]
    img[y : y + 16, x : x + 16] = rgb
    return img


# the small synthetic config of the session fixtures
SMALL = {
    "num_tasks": 2,
    "episodes_per_task": 2,
    "min_length": 10,
    "max_length": 14,
    "image_size": 32,
    "seed": 3,
}
