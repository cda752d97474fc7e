"""The ``data.synthetic`` section: what :func:`framework.data.synthetic.write_synthetic_dataset` writes.

Its own light module (pydantic only), so that validating an experiment file does not import the writer.
"""

from __future__ import annotations

from pydantic import Field, model_validator

from framework.core.config import StrictModel


class SyntheticDataConfig(StrictModel):
    """Procedural tabletop dataset written to ``data.dataset`` when that directory does not exist yet.

    It is a real LeRobot v3.0 dataset (two static cameras, a wrist camera, end-effector positions,
    camera calibration, one instruction per episode) plus a paired demonstration dataset of another
    embodiment, so that training and tests need no simulator.
    """

    num_tasks: int = Field(4, ge=1, le=16)  # distinct tasks (instructions)
    episodes_per_task: int = Field(6, ge=1)  # robot episodes per task (each gets one paired demo)
    min_length: int = Field(40, ge=8)  # shortest episode, frames
    max_length: int = Field(60, ge=8)  # longest episode, frames
    image_size: int = Field(64, ge=16)  # square camera images, pixels
    fps: int = Field(20, ge=1)  # frames per second of the recorded episodes
    use_videos: bool = True  # mp4 camera streams (True) or PNG images in the parquet files (False)
    seed: int = 0  # generator seed: same seed, same dataset

    @model_validator(mode="after")
    def _lengths(self) -> SyntheticDataConfig:
        if self.max_length < self.min_length:
            raise ValueError(f"max_length ({self.max_length}) must be >= min_length ({self.min_length})")
        return self
