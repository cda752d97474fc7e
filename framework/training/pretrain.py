"""Run directories of the ``dcvla pretrain`` commands: progress metrics, checkpoints, resume.

Layout of a pretraining run directory::

    out/pretrain.json        # the command's options (checked on --resume)
    out/metrics.jsonl        # one line per step: {"step": ..., "loss/...": ..., "time": ...}
    out/tensorboard/, wandb/ # with --loggers tensorboard / wandb (framework.rundir.trackers)
    out/checkpoints/...      # periodic checkpoints (framework.rundir.checkpoint): weights + optimizer + RNG
    out/model.safetensors    # the final weights, in the format the methods load

The frame-pair sampler is a seeded generator whose state travels in the checkpoint, so a resumed run draws
exactly the pairs an uninterrupted one would have drawn.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from framework.core.atomic import atomic_write_file
from framework.core.errors import InvalidInputError, TrainingInterrupted
from framework.core.signals import signals_to_flag
from framework.rundir.checkpoint import (
    latest_checkpoint,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from framework.rundir.layout import METRICS_FILE, trim_metrics
from framework.rundir.trackers import build_trackers, check_names

OPTIONS_FILE = "pretrain.json"
WEIGHTS_FILE = "model.safetensors"


class FramePairSampler:
    """Endless random batches of frame pairs ``(o_t, o_{t+K})`` of one camera, uint8 ``(B, 3, H, W)`` each.

    ``t`` is drawn uniformly over every frame of every episode that has a frame ``K`` steps later. The
    sampler's position is its NumPy generator state (:meth:`state_dict` / :meth:`load_state_dict`).

    Args:
        dataset: The :class:`~framework.data.lerobot_v3.LeRobotV3Dataset`.
        camera: Its camera feature to read.
        offset: ``K``, frames between the two frames of a pair.
        batch_size: Pairs per batch.
        seed: Sampling seed.
    """

    def __init__(self, dataset: Any, camera: str, offset: int, batch_size: int, seed: int) -> None:
        self.dataset = dataset
        self.camera = camera
        self.offset = offset
        self.batch_size = batch_size
        self.starts = [(ep.index, ep.length - offset) for ep in dataset.episodes if ep.length > offset]
        counts = np.array([n for _, n in self.starts], dtype=np.float64)
        self.weights = counts / counts.sum()
        self.rng = np.random.default_rng(seed)

    def __iter__(self) -> FramePairSampler:
        return self

    def __next__(self) -> tuple[torch.Tensor, torch.Tensor]:
        pairs = []
        for i in self.rng.choice(len(self.starts), size=self.batch_size, p=self.weights):
            episode, num_starts = self.starts[i]
            t = int(self.rng.integers(0, num_starts))
            pairs.append(self.dataset.read_frames(self.camera, episode, [t, t + self.offset]))  # (2, H, W, 3)
        frames = torch.from_numpy(np.stack(pairs)).permute(0, 1, 4, 2, 3).contiguous()  # (B, 2, 3, H, W)
        return frames[:, 0], frames[:, 1]

    def state_dict(self) -> dict[str, Any]:
        """The generator state (the sampler's position)."""
        return self.rng.bit_generator.state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a :meth:`state_dict`."""
        self.rng.bit_generator.state = state


class PretrainRun:
    """One pretraining run directory: validation, resume, per-step metrics, checkpoints, final weights.

    Args:
        out: The run directory.
        options: The command's options (JSON-serializable); a resumed run must pass the same ones.
        modules: The trained modules by name (checkpointed as ``NAME.PARAM`` tensors, plus their buffers).
        optimizer: Their optimizer.
        samplers: The frame-pair samplers whose positions are checkpointed.
        checkpoint_every: Steps between checkpoints (one is always written at the last step).
        resume: Continue from the latest checkpoint of ``out`` when there is one.
        keep: Checkpoints kept.
        loggers: Experiment trackers (:data:`~framework.rundir.trackers.TRACKERS`; jsonl always): each
            step's losses go to all of them, the options as hyperparameters.
        name: The run's name in the trackers (W&B display name and group; default: ``out``'s name).

    Raises:
        InvalidInputError: ``out`` is a file, holds a finished run or checkpoints without ``resume``, or was
            started with other options.
    """

    def __init__(
        self,
        out: Path,
        options: dict[str, Any],
        modules: dict[str, nn.Module],
        optimizer: torch.optim.Optimizer,
        samplers: list[FramePairSampler],
        checkpoint_every: int,
        resume: bool,
        keep: int = 2,
        loggers: Sequence[str] = ("jsonl",),
        name: str | None = None,
    ) -> None:
        if checkpoint_every < 1:
            raise InvalidInputError("--checkpoint-every must be >= 1")
        self.loggers = check_names(loggers, "--loggers")
        self.out = Path(out)
        self.options = options
        self.modules = modules
        self.optimizer = optimizer
        self.samplers = samplers
        self.checkpoint_every = checkpoint_every
        self.keep = keep
        self.name = name or Path(out).name
        self.start_step = self._prepare(resume)
        self.last_checkpoint: Path | None = None

    def _prepare(self, resume: bool) -> int:
        """Check or create the directory; load the checkpoint to resume from; return its step (0: fresh)."""
        out = self.out
        if out.exists() and not out.is_dir():
            raise InvalidInputError(f"{out}: --out is a run directory, not a file")
        existing = latest_checkpoint(out) if out.is_dir() else None
        if existing is None:
            if (out / WEIGHTS_FILE).exists():
                raise InvalidInputError(f"{out}: already holds a finished run; choose a new --out directory")
            out.mkdir(parents=True, exist_ok=True)
            atomic_write_file(out / OPTIONS_FILE, lambda p: p.write_text(json.dumps(self.options, indent=2)))
            (out / METRICS_FILE).unlink(missing_ok=True)
            return 0
        if not resume:
            state = "a finished run" if (out / WEIGHTS_FILE).exists() else "checkpoints of an unfinished run"
            raise InvalidInputError(
                f"{out}: this directory already holds {state}; pass --resume to "
                "continue it or choose a new --out directory"
            )
        saved = json.loads((out / OPTIONS_FILE).read_text()) if (out / OPTIONS_FILE).is_file() else None
        if saved != self.options:
            raise InvalidInputError(
                f"{out / OPTIONS_FILE}: the options differ from the ones this run was started with "
                f"({saved}); resume with the same options or choose a new --out directory"
            )
        ckpt = load_checkpoint(existing)
        for name, module in self.modules.items():
            prefix = f"{name}."
            module.load_state_dict(
                {k[len(prefix) :]: v for k, v in ckpt.model.items() if k.startswith(prefix)}
            )
            buffers = ckpt.training_state["buffers"][name]
            for key, buf in module.named_buffers():
                buf.copy_(buffers[key])
        self.optimizer.load_state_dict(ckpt.training_state["optimizer"])
        for sampler, state in zip(self.samplers, ckpt.training_state["samplers"], strict=True):
            sampler.load_state_dict(state)
        set_rng_state(ckpt.training_state["rng"])
        trim_metrics(out, ckpt.step)
        return ckpt.step

    def checkpoint(self, step: int) -> Path:
        """Write checkpoint ``step`` (weights, optimizer, RNG, sampler positions, buffers) atomically."""
        model = {f"{n}.{k}": v for n, m in self.modules.items() for k, v in m.state_dict().items()}
        state = {
            "optimizer": self.optimizer.state_dict(),
            "rng": rng_state(),
            "samplers": [s.state_dict() for s in self.samplers],
            "buffers": {
                n: {k: b.detach().cpu().clone() for k, b in m.named_buffers()}
                for n, m in self.modules.items()
            },
        }
        self.last_checkpoint = save_checkpoint(
            self.out, step, model, state, {"options": self.options}, self.keep, every=self.checkpoint_every
        )
        return self.last_checkpoint

    def run(self, train: Callable[[Callable[[int, dict[str, float]], None]], None], steps: int) -> None:
        """Call ``train(on_step)``; ``on_step(step, losses)`` logs, checkpoints and stops on SIGTERM/SIGINT.

        Args:
            train: Runs the optimizer steps ``start_step + 1 .. steps``, calling ``on_step`` after each
                (1-based step, ``{"loss/NAME": value}``).
            steps: The last step.

        Raises:
            TrainingInterrupted: SIGTERM/SIGINT arrived; a checkpoint of the last completed step was written.
        """
        trackers = build_trackers(
            self.loggers, self.out, self.name, "pretrain", self.out / METRICS_FILE, self.start_step
        )
        with trackers, signals_to_flag() as stop:
            trackers.log_hparams(self.options)

            def on_step(step: int, losses: dict[str, float]) -> None:
                trackers.log_scalars(step, losses)
                saved = step % self.checkpoint_every == 0 or step == steps
                if saved:
                    self.checkpoint(step)
                if stop.signum is not None and step < steps:
                    if not saved:
                        self.checkpoint(step)
                    raise TrainingInterrupted(stop.signum, step, self.last_checkpoint)

            train(on_step)

    def write_weights(self, write: Callable[[Path], None]) -> Path:
        """Write the final weights to ``out/model.safetensors`` atomically with ``write(path)``."""
        path = self.out / WEIGHTS_FILE
        atomic_write_file(path, write)
        return path
