"""The ``jsonl`` tracker: one JSON object per logged step, appended to ``metrics.jsonl``."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np


class JsonlTracker:
    """Appends ``{"step": ..., **scalars, "time": unix seconds}`` lines, flushed after each.

    The file is the run's source of truth (:data:`framework.rundir.layout.METRICS_FILE`): a scalar that
    was not measured is written as ``null``. Hyperparameters live in ``config.yaml`` and videos in the
    evaluation folder, so :meth:`log_hparams` and :meth:`log_video` write nothing.

    Args:
        path: The metrics file (created if missing, else appended to).
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._file = self.path.open("a")

    def log_scalars(self, step: int, scalars: Mapping[str, float | None]) -> None:
        """Append one line for ``step``."""
        self._file.write(json.dumps({"step": step, **scalars, "time": time.time()}) + "\n")
        self._file.flush()

    def log_hparams(self, config: Mapping[str, Any]) -> None:
        """Nothing: the run directory's ``config.yaml`` holds the config."""

    def log_video(self, tag: str, video: Path | np.ndarray, step: int, fps: int) -> None:
        """Nothing: the videos are files of their own."""

    def close(self) -> None:
        """Close the file."""
        self._file.close()
