"""The ``wandb`` tracker: a Weights & Biases run kept in ``RUN_DIR/wandb``.

Without an API key (``WANDB_API_KEY`` unset and no ``~/.netrc`` / ``$NETRC`` entry for the W&B host) the
run is written offline (``RUN_DIR/wandb/offline-run-*``) and nothing touches the network; upload it later
with ``wandb sync RUN_DIR/wandb/offline-run-*``. ``WANDB_MODE`` (online / offline / disabled), when set,
decides instead; ``WANDB_PROJECT`` and ``WANDB_ENTITY`` are honoured (project default: dcvla).
"""

from __future__ import annotations

import netrc
import os
import secrets
from collections.abc import Mapping
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import numpy as np

from framework.core.atomic import atomic_write_text
from framework.core.errors import InvalidInputError
from framework.rundir.trackers.media import gif_bytes, video_frames

DEFAULT_PROJECT = "dcvla"  # the W&B project when WANDB_PROJECT is unset
DEFAULT_HOST = "https://api.wandb.ai"  # W&B's API host when WANDB_BASE_URL is unset


def has_api_key() -> bool:
    """Whether a W&B API key is set: ``WANDB_API_KEY``, or a netrc entry for the W&B API host."""
    if os.environ.get("WANDB_API_KEY"):
        return True
    host = urlparse(os.environ.get("WANDB_BASE_URL") or DEFAULT_HOST).hostname or ""
    path = os.environ.get("NETRC") or os.path.join(os.path.expanduser("~"), ".netrc")
    try:
        entry = netrc.netrc(path).authenticators(host)
    except (OSError, netrc.NetrcParseError):  # no file, unreadable or malformed: no key from it
        return False
    return bool(entry and entry[2])


def default_mode() -> str | None:
    """The mode to pass to ``wandb.init``: None when ``WANDB_MODE`` decides, else online iff a key is set."""
    if os.environ.get("WANDB_MODE"):
        return None
    return "online" if has_api_key() else "offline"


def _wandb() -> Any:
    """The ``wandb`` module, or a message naming the ``track`` extra."""
    try:
        import wandb
    except ImportError as exc:
        raise InvalidInputError(
            f"train.loggers: wandb needs the `track` extra: pip install 'dcvla[track]' ({exc})"
        ) from exc
    return wandb


class WandbTracker:
    """Scalars in the run's history, the config as its config, videos as ``wandb.Video`` media.

    A training (or pretraining) run keeps its W&B run id in ``RUN_DIR/wandb/<job_type>.id``, so a resumed
    run continues the same W&B run; each ``dcvla eval`` is a run of its own (job type eval) in the same
    group (the dcvla run's name).

    Args:
        run_dir: The run directory (W&B's files go to ``run_dir/wandb``).
        run_name: The dcvla run's name: the W&B run's display name and group.
        job_type: ``train``, ``pretrain`` or ``eval``.
        resume: Continue the W&B run whose id the run directory keeps (when it keeps one).
    """

    def __init__(self, run_dir: Path, run_name: str, job_type: str, resume: bool = False) -> None:
        wandb = _wandb()
        self.media_dir = Path(run_dir) / "wandb" / "media"
        self.media_dir.mkdir(parents=True, exist_ok=True)
        id_file = Path(run_dir) / "wandb" / f"{job_type}.id"
        run_id = id_file.read_text().strip() if resume and id_file.is_file() else None
        if run_id is None:
            run_id = secrets.token_hex(4)  # 8 characters of [0-9a-f], as W&B's own ids are short
            if job_type != "eval":
                atomic_write_text(id_file, run_id + "\n")
        self.run = wandb.init(
            project=os.environ.get("WANDB_PROJECT") or DEFAULT_PROJECT,
            name=run_name if job_type != "eval" else f"{run_name} eval",
            group=run_name,
            job_type=job_type,
            id=run_id,
            resume="allow" if resume else None,
            dir=str(run_dir),
            mode=default_mode(),
            settings=wandb.Settings(console="off"),  # the CLI's own output stays as it is
        )
        self._wandb = wandb

    def log_scalars(self, step: int, scalars: Mapping[str, float | None]) -> None:
        """One history row at ``step`` with the measured values."""
        row = {name: float(value) for name, value in scalars.items() if value is not None}
        if row:
            self.run.log(row, step=step)

    def log_hparams(self, config: Mapping[str, Any]) -> None:
        """The run's config: the nested resolved config."""
        self.run.config.update(dict(config), allow_val_change=True)

    def log_video(self, tag: str, video: Path | np.ndarray, step: int, fps: int) -> None:
        """A ``wandb.Video`` of the mp4 file (frames: written as a GIF under ``wandb/media`` first)."""
        if isinstance(video, Path):
            media = self._wandb.Video(str(video), format=video.suffix.lstrip(".") or "mp4")
        else:
            frames = video_frames(tag, video)
            path = self.media_dir / f"{tag.replace('/', '_')}_{step}.gif"
            path.write_bytes(gif_bytes(frames, fps))
            media = self._wandb.Video(str(path), format="gif")
        self.run.log({tag: media}, step=step)

    def close(self) -> None:
        """Finish the run (an offline run is then complete on disk, ready for ``wandb sync``)."""
        self.run.finish()
