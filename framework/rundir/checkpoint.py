"""Training checkpoints: written atomically, found again for ``--resume``.

Layout of a run directory::

    run_dir/checkpoints/step_00000500/model.safetensors     # Policy state dict (backbone.* + method.*)
    run_dir/checkpoints/step_00000500/training_state.pt     # optimizer, scheduler, RNG, data position
    run_dir/checkpoints/step_00000500/meta.json             # step, time, normalizer, dimensions
    run_dir/checkpoints/latest                              # name of the newest complete checkpoint

A checkpoint is written into a hidden temporary directory and renamed into place, and ``latest`` is
replaced atomically afterwards, so a crash at any moment leaves the previous checkpoint intact. The
hidden directory a killed process leaves behind is never read, and the next checkpoint removes it.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from framework.core.atomic import atomic_write_text
from framework.core.errors import InvalidInputError

MODEL_FILE = "model.safetensors"
STATE_FILE = "training_state.pt"
META_FILE = "meta.json"
LATEST = "latest"


def checkpoint_dir(run_dir: Path) -> Path:
    """``run_dir/checkpoints``."""
    return Path(run_dir) / "checkpoints"


def rng_state() -> dict[str, Any]:
    """Python, NumPy and torch (CPU and CUDA) RNG states."""
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` captured."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


@dataclass
class Checkpoint:
    """A loaded checkpoint.

    Attributes:
        path: Its directory.
        step: Optimizer steps completed.
        model: Policy state dict.
        training_state: Optimizer/scheduler/RNG/data-position state (empty when only weights were read).
        meta: Contents of meta.json.
    """

    path: Path
    step: int
    model: dict[str, torch.Tensor]
    training_state: dict[str, Any]
    meta: dict[str, Any]


def save_checkpoint(
    run_dir: Path,
    step: int,
    model_state: dict[str, torch.Tensor],
    training_state: dict[str, Any],
    meta: dict[str, Any],
    keep: int,
    every: int | None = None,
) -> Path:
    """Write checkpoint ``step`` atomically, point ``latest`` at it and prune old ones.

    With ``every`` (the run's checkpoint interval), a checkpoint off the interval (written when SIGTERM
    stopped the run) is deleted as soon as a later one exists, and does not count against ``keep``: an
    interrupted run keeps the same interval checkpoints (a learning curve's points) as an uninterrupted one.

    Args:
        run_dir: The run directory.
        step: Optimizer steps completed.
        model_state: Policy state dict (tensors are made contiguous CPU copies).
        training_state: Picklable optimizer/scheduler/RNG/data state.
        meta: JSON-serializable metadata (normalizer, dimensions, ...).
        keep: Number of most recent checkpoints to keep (of those on the interval, with ``every``).
        every: Steps between the run's regular checkpoints (None: every checkpoint counts as regular).

    Returns:
        The checkpoint directory.
    """
    root = checkpoint_dir(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"step_{step:08d}"
    for stale in root.glob(".step_*"):  # half-written by a process that was killed (one writer per run)
        shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{final.name}."))
    try:
        tensors = {k: v.detach().to("cpu").contiguous() for k, v in model_state.items()}
        save_file(tensors, str(tmp / MODEL_FILE), metadata={"format": "pt", "step": str(step)})
        torch.save(training_state, tmp / STATE_FILE)
        (tmp / META_FILE).write_text(json.dumps({"step": step, **meta}, indent=2))
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    atomic_write_text(root / LATEST, final.name + "\n")
    _prune(root, final, keep, every)
    return final


def _prune(root: Path, final: Path, keep: int, every: int | None) -> None:
    """Delete the superseded off-interval checkpoints, then all but the ``keep`` newest regular ones."""
    regular = []
    for path in sorted(p for p in root.glob("step_*") if p.is_dir()):
        number = path.name.removeprefix("step_")
        if not (every is not None and number.isdigit() and int(number) % every != 0):
            regular.append(path)
        elif path != final:
            shutil.rmtree(path, ignore_errors=True)
    for old in regular[:-keep]:
        if old != final:
            shutil.rmtree(old, ignore_errors=True)


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint of ``run_dir``, or None."""
    root = checkpoint_dir(run_dir)
    pointer = root / LATEST
    if pointer.is_file():
        candidate = root / pointer.read_text().strip()
        if (candidate / MODEL_FILE).is_file() and (candidate / META_FILE).is_file():
            return candidate
    complete = sorted(
        p for p in root.glob("step_*") if (p / META_FILE).is_file() and (p / MODEL_FILE).is_file()
    )
    return complete[-1] if complete else None


def resolve_checkpoint(path: Path) -> Path:
    """Accept a checkpoint directory or a run directory (its latest checkpoint)."""
    path = Path(path)
    if (path / MODEL_FILE).is_file():
        return path
    found = latest_checkpoint(path)
    if found is None:
        raise InvalidInputError(
            f"{path}: no checkpoint found (expected {MODEL_FILE} or checkpoints/{LATEST})"
        )
    return found


def load_checkpoint(path: Path, with_training_state: bool = True) -> Checkpoint:
    """Load a checkpoint directory, or the latest checkpoint of a run directory."""
    ckpt = resolve_checkpoint(path)
    try:
        meta = json.loads((ckpt / META_FILE).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"{ckpt / META_FILE}: unreadable checkpoint metadata ({exc})") from exc
    model = load_file(str(ckpt / MODEL_FILE))
    state: dict[str, Any] = {}
    if with_training_state:
        state = torch.load(ckpt / STATE_FILE, map_location="cpu", weights_only=False)
    return Checkpoint(path=ckpt, step=int(meta["step"]), model=model, training_state=state, meta=meta)


def locate_run_checkpoint(path: Path, config_name: str = "config.yaml") -> tuple[Path, Path]:
    """The run directory and checkpoint directory of a run directory or one of its checkpoints.

    Args:
        path: A run directory (its latest checkpoint) or one of its ``checkpoints/step_XXXXXXXX``.
        config_name: The run's resolved config file, found in the run directory.

    Returns:
        ``(run_dir, checkpoint_dir)``.

    Raises:
        InvalidInputError: No checkpoint there, or no run config above the checkpoint.
    """
    path = Path(path)
    ckpt = resolve_checkpoint(path)
    run_dir = path if ckpt != path else ckpt.parent.parent
    if ckpt == path and ckpt.parent.name != checkpoint_dir(run_dir).name:
        raise InvalidInputError(
            f"{path}: a checkpoint outside a run directory (expected RUN/checkpoints/step_XXXXXXXX)"
        )
    if not (run_dir / config_name).is_file():
        raise InvalidInputError(f"{run_dir}: not a run directory (no {config_name} next to checkpoints/)")
    return run_dir, ckpt
