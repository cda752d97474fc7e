"""The ``tensorboard`` tracker: event files in ``RUN_DIR/tensorboard`` through ``torch.utils.tensorboard``.

``torch.utils.tensorboard.SummaryWriter`` ships with torch and needs only the ``tensorboard`` package
(the ``track`` extra), the same package whose event reader reads the files back; ``tensorboardX`` would
be a second writer to depend on. Videos go in as animated GIF images, TensorBoard's own video format
(``SummaryWriter.add_video`` would need moviepy to make them; Pillow does it here).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from framework.core.errors import InvalidInputError
from framework.rundir.trackers import flatten_config
from framework.rundir.trackers.media import gif_bytes, video_frames


def _summary_writer() -> Any:
    """``torch.utils.tensorboard.SummaryWriter``, or a message naming the ``track`` extra."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as exc:
        raise InvalidInputError(
            f"train.loggers: tensorboard needs the `track` extra: pip install 'dcvla[track]' ({exc})"
        ) from exc
    return SummaryWriter


class TensorBoardTracker:
    """Scalars, the config (as hparams and as YAML text) and videos (GIF images) in TensorBoard files.

    Args:
        log_dir: The event-file folder (``RUN_DIR/tensorboard``; created).
        purge_step: A resumed run's first step to redo: TensorBoard hides the events an earlier process
            logged at this step and later (0: a fresh run).
    """

    def __init__(self, log_dir: Path, purge_step: int = 0) -> None:
        writer = _summary_writer()
        self.writer = writer(log_dir=str(log_dir), purge_step=purge_step + 1 if purge_step else None)

    def log_scalars(self, step: int, scalars: Mapping[str, float | None]) -> None:
        """One scalar event per measured value, tagged with its name."""
        for name, value in scalars.items():
            if value is not None:
                self.writer.add_scalar(name, float(value), step)
        self.writer.flush()

    def log_hparams(self, config: Mapping[str, Any]) -> None:
        """The flattened config in the HParams tab and the whole config as YAML under the text tag config."""
        import yaml
        from torch.utils.tensorboard.summary import hparams

        for summary in hparams(flatten_config(config), {}):
            self.writer.file_writer.add_summary(summary)
        text = yaml.safe_dump(dict(config), sort_keys=False)
        self.writer.add_text("config", "```yaml\n" + text + "```")  # markdown: a code block
        self.writer.flush()

    def log_video(self, tag: str, video: Path | np.ndarray, step: int, fps: int) -> None:
        """One animated GIF image event (TensorBoard's Images tab plays it)."""
        from tensorboard.compat.proto.summary_pb2 import Summary

        frames = video_frames(tag, video)
        _, height, width, _ = frames.shape
        image = Summary.Image(
            height=height, width=width, colorspace=3, encoded_image_string=gif_bytes(frames, fps)
        )
        self.writer.file_writer.add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), step)
        self.writer.flush()

    def close(self) -> None:
        """Flush and close the event file."""
        self.writer.close()
