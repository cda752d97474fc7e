"""The training loop: one explicit loop on accelerate.

Single process: ``dcvla train FILE``. Several GPUs or nodes: ``accelerate launch -m framework.cli train FILE``
(or ``torchrun -m framework.cli train FILE``); each process reads its own shard of the deterministic sample
order (rows ``rank::world_size`` of each global batch of ``train.batch_size``), accelerate wraps the model
for DDP and averages gradients. What keeps ``N x batch B/N`` equal to ``1 x batch B``:

- the flow-matching noise and times are drawn for the global batch from one generator seeded alike on
  every process, each keeping its rows, and the action loss is normalized by the global mask count
  (:mod:`framework.core.shard`);
- the logged loss terms are averaged over the processes (the global batch's values);
- every process holds the same weights and optimizer state, but its own global RNG stream (dropout): rank 0
  draws what a 1-process run draws, rank ``r > 0`` is seeded from ``(seed, r)`` (:func:`process_seed`), and
  each rank's RNG state travels in the checkpoint (``rng_per_process``), so a resumed run continues every
  stream;
- one small all-reduce per step makes every process agree on a non-finite loss and on a SIGTERM/SIGINT any
  of them received, so they stop at the same step and checkpoint together;
- only the main process writes the run directory (config, status, metrics, checkpoints); the others read
  it (``--resume``), and build their data after it (``main_process_first``: the demo-feature cache and a
  generated dataset are written once).

What a run directory receives, and who owns each file's name and format: :mod:`framework.rundir.layout`
(``config.yaml  run.json  normalizer.json  status.json  metrics.jsonl``) and
:mod:`framework.rundir.checkpoint` (``checkpoints/``).
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
import yaml

from framework.config.loader import Run, dump_config
from framework.core.atomic import atomic_write_text
from framework.core.device import resolve_auto_device
from framework.core.errors import InvalidInputError, NonFiniteLossError, TrainingInterrupted
from framework.core.shard import BatchShard
from framework.core.signals import signals_to_flag
from framework.policy import Policy, build_policy
from framework.rundir.checkpoint import (
    latest_checkpoint,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from framework.rundir.layout import (
    METRICS_FILE,
    NORMALIZER_FILE,
    Attempt,
    prepare_run_dir,
    read_status,
    recording_failure,
    refresh_config,
    same_training_config,
    trim_metrics,
    write_status,
)
from framework.rundir.trackers import Trackers, build_trackers
from framework.training.data import TrainingData, build_training_data
from framework.training.plots import plot_metrics
from framework.training.precision import make_accelerator, resolve_mixed_precision
from framework.training.sampler import ResumableSampler
from framework.training.schedule import make_scheduler

log = logging.getLogger(__name__)


@dataclass
class TrainResult:
    """Where a finished run left its outputs."""

    run_dir: Path
    step: int
    checkpoint: Path
    final_loss: float | None


def seed_everything(seed: int) -> None:
    """Seed Python, NumPy and torch."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def process_seed(seed: int, rank: int) -> int:
    """The seed of process ``rank``'s global RNGs (the dropout masks) in a run seeded ``seed``.

    Rank 0 keeps ``seed``, so that a 1-process run and rank 0 of several draw alike; every other rank gets
    its own seed from ``SeedSequence([seed, rank])``, so that the ranks' dropout masks differ (with one seed
    everywhere, row ``i`` of every rank's batch would get the same mask).

    Args:
        seed: ``train.seed``.
        rank: The process index.

    Returns:
        A seed in ``[0, 2**32)`` for ``rank > 0``; ``seed`` itself for rank 0.
    """
    if rank == 0:
        return seed
    return int(np.random.SeedSequence([seed % 2**64, rank]).generate_state(1)[0])


def restore_rng(training_state: dict[str, Any], rank: int, num_processes: int, seed: int, step: int) -> None:
    """Restore this process's global RNG state from a checkpoint's training state.

    A checkpoint written by the same number of processes holds every rank's state (``rng_per_process``);
    otherwise (a 1-process checkpoint, another world size) rank 0 restores the saved ``rng`` and rank
    ``r > 0`` starts a fresh stream, :func:`process_seed` of ``(seed + step, r)``.

    Args:
        training_state: ``Checkpoint.training_state``.
        rank: The process index.
        num_processes: Processes of the resumed run.
        seed: ``train.seed``.
        step: The checkpoint's step.
    """
    states = training_state.get("rng_per_process")
    if states is not None and len(states) == num_processes:
        set_rng_state(states[rank])
        return
    set_rng_state(training_state["rng"])
    if rank:
        seed_everything(process_seed(seed + step, rank))


def gather_rng_states(shard: BatchShard) -> list[dict[str, Any]] | None:
    """Every process's global RNG state, in rank order (a collective: every rank calls it); None for 1."""
    return None if shard.count == 1 else shard.gather_objects([rng_state()])


def _to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    return {
        k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v for k, v in batch.items()
    }


def make_optimizer(policy: Policy, config: Any) -> torch.optim.Optimizer:
    """The training loop's AdamW over the trainable parameters (fused where torch has it built).

    Args:
        policy: The policy.
        config: A :class:`~framework.config.schema.TrainConfig` (lr, betas, eps, weight_decay).
    """
    params = [p for p in policy.parameters() if p.requires_grad]
    if not params:
        raise InvalidInputError("every parameter is frozen: check backbone.tune_* and the method's config")
    kwargs = dict(lr=config.lr, betas=tuple(config.betas), eps=config.eps, weight_decay=config.weight_decay)
    try:  # fused AdamW runs on CPU and CUDA in recent torch; fall back where it is not built
        return torch.optim.AdamW(params, fused=True, **kwargs)
    except (RuntimeError, TypeError):
        return torch.optim.AdamW(params, **kwargs)


def launched_rank() -> int:
    """This process's global rank as the launcher (torchrun / accelerate launch / SLURM) set ``RANK`` (0)."""
    return int(os.environ.get("RANK", "0"))


def agree_across_processes(
    nonfinite: bool, signum: int | None, device: torch.device
) -> tuple[bool, int | None]:
    """Whether any process saw a non-finite loss, and a stop signal any process received.

    One all-reduce (max) of two integers when a process group is running; the local values otherwise.

    Args:
        nonfinite: This process's loss is NaN/inf.
        signum: The signal this process received (None: none).
        device: The tensor's device (the process group's backend must reach it: CPU for gloo).

    Returns:
        ``(any non-finite, the largest signal number received by any process or None)``.
    """
    if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() == 1:
        return nonfinite, signum
    flags = torch.tensor([int(nonfinite), signum or 0], dtype=torch.int64, device=device)
    dist.all_reduce(flags, op=dist.ReduceOp.MAX)
    return bool(flags[0]), int(flags[1]) or None


def mean_across_processes(values: dict[str, torch.Tensor]) -> dict[str, float]:
    """The mean over processes of each scalar (the same keys on every process); local values for one."""
    names = sorted(values)
    stacked = torch.stack([values[k].detach().float().reshape(()) for k in names])
    if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
        dist.all_reduce(stacked, op=dist.ReduceOp.SUM)
        stacked = stacked / dist.get_world_size()
    return dict(zip(names, stacked.tolist(), strict=True))


def _finished_result(run: Run, run_dir: Path) -> TrainResult | None:
    """The result of an already finished run with the same config, or None."""
    status = read_status(run_dir) if run_dir.exists() else None
    checkpoint = latest_checkpoint(run_dir) if status else None
    if not status or status["state"] != "finished" or checkpoint is None:
        return None
    if not same_training_config(run, run_dir):
        return None
    lines = (run_dir / METRICS_FILE).read_text().splitlines() if (run_dir / METRICS_FILE).is_file() else []
    final_loss = json.loads(lines[-1])["loss"] if lines else None
    return TrainResult(
        run_dir=run_dir, step=int(status["step"]), checkpoint=checkpoint, final_loss=final_loss
    )


def train(
    run: Run, run_dir: Path, resume: bool = False, command: str = "", progress: bool = True
) -> TrainResult:
    """Train one run to ``train.steps`` optimizer steps (or continue it with ``resume``).

    Args:
        run: The resolved run (config + grid point).
        run_dir: Its directory (created; must not hold checkpoints unless ``resume``).
        resume: Continue from the latest checkpoint of ``run_dir`` when there is one.
        command: The one-line command that reruns this run (stored in ``run.json``).
        progress: Show a progress bar.

    Returns:
        The final step, checkpoint and loss.

    Raises:
        TrainingInterrupted: SIGTERM/SIGINT; a checkpoint of the last completed step was written.
        NonFiniteLossError: A NaN/inf loss or gradient; nothing is written over the last good checkpoint.
        DatasetError: A damaged or mismatching dataset file, found while preparing data or training.

    Whatever fails after the run directory is prepared leaves ``status.json`` at "failed" with the
    error's message (:func:`~framework.rundir.layout.recording_failure`), never at "running".

    Under a launcher (``RANK`` set), only rank 0 writes the run directory; every rank makes the same
    checks and resumes from the same checkpoint (nothing is written before all ranks have started).
    """
    run_dir = Path(run_dir)
    main = launched_rank() == 0
    finished = _finished_result(run, run_dir)
    if finished is not None:
        if main:
            refresh_config(run, run_dir)
        log.info(
            "%s already finished (%d steps); use --out to train it again elsewhere", run_dir, finished.step
        )
        return finished
    resume_from = prepare_run_dir(run, run_dir, resume, command, writes=main)
    previous = read_status(run_dir) if resume_from is not None else None
    with recording_failure(run_dir, step=int(previous.get("step", 0)) if previous else 0) as attempt:
        return _train_attempt(run, run_dir, resume_from, progress, attempt)


def _train_attempt(
    run: Run, run_dir: Path, resume_from: Path | None, progress: bool, attempt: Attempt
) -> TrainResult:
    """The body of :func:`train` once its run directory is prepared; keeps ``attempt`` current."""
    from tqdm.auto import tqdm

    cfg = run.config
    tcfg = cfg.train
    precision = resolve_mixed_precision(tcfg.mixed_precision, resolve_auto_device(tcfg.device))
    accelerator = make_accelerator(precision, cpu=tcfg.device == "cpu", step_scheduler_with_optimizer=False)
    if tcfg.batch_size % accelerator.num_processes:
        raise InvalidInputError(
            f"train.batch_size ({tcfg.batch_size}) must be divisible by the number of processes "
            f"({accelerator.num_processes})"
        )
    attempt.writes_files = accelerator.is_main_process
    per_process_batch = tcfg.batch_size // accelerator.num_processes
    seed_everything(tcfg.seed)

    with accelerator.main_process_first():  # the main process writes synthetic data / demo features first
        data: TrainingData = build_training_data(cfg)
        seed_everything(tcfg.seed)  # model init does not depend on how much randomness data loading used
        policy = build_policy(cfg, action_dim=data.action_dim)
        data.attach_method(policy.method, device=accelerator.device)
    if accelerator.process_index:  # its own dropout masks (rank 0 keeps the 1-process stream)
        seed_everything(process_seed(tcfg.seed, accelerator.process_index))
    optimizer = make_optimizer(policy, tcfg)
    scheduler = make_scheduler(optimizer, tcfg.warmup_steps, tcfg.steps, tcfg.scheduler)
    # the same seed on every process: each draws the global batch's noise and keeps its rows (BatchShard)
    noise = torch.Generator(device=accelerator.device).manual_seed(tcfg.seed + 1)
    shard = BatchShard(accelerator.process_index, accelerator.num_processes)

    step = 0
    if resume_from is not None:
        ckpt = load_checkpoint(resume_from)
        policy.load_state_dict(ckpt.model)
        optimizer.load_state_dict(ckpt.training_state["optimizer"])
        scheduler.load_state_dict(ckpt.training_state["scheduler"])
        restore_rng(
            ckpt.training_state, accelerator.process_index, accelerator.num_processes, tcfg.seed, ckpt.step
        )
        noise.set_state(ckpt.training_state["noise_rng"])
        step = attempt.step = ckpt.step
        if accelerator.is_main_process:
            trim_metrics(run_dir, step)
        log.info("resuming %s from step %d (%s)", run.name, step, ckpt.path)
    elif accelerator.is_main_process:
        atomic_write_text(run_dir / NORMALIZER_FILE, json.dumps(data.normalizer.to_dict(), indent=2))

    sampler = ResumableSampler(
        len(data.samples),
        seed=tcfg.seed,
        rank=accelerator.process_index,
        world_size=accelerator.num_processes,
        start=step * per_process_batch,
    )
    loader = data.dataloader(per_process_batch, sampler, seed=tcfg.seed)
    policy, optimizer = accelerator.prepare(policy, optimizer)
    policy.train()

    def checkpoint_now() -> Path:
        """Rank 0 writes the checkpoint: weights, optimizer state and the RNG state of every rank."""
        path = run_dir / "checkpoints" / f"step_{step:08d}"
        per_process = gather_rng_states(shard)
        if accelerator.is_main_process:
            unwrapped: Policy = accelerator.unwrap_model(policy)
            state = {
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "rng": rng_state(),
                "noise_rng": noise.get_state(),
                **({"rng_per_process": per_process} if per_process is not None else {}),
                "samples_consumed_per_process": step * per_process_batch,
            }
            meta = {
                "run": run.name,
                "normalizer": data.normalizer.to_dict(),
                "mixed_precision": precision,  # what train.mixed_precision resolved to on this machine
                **data.describe(),
            }
            path = save_checkpoint(
                run_dir,
                step,
                unwrapped.state_dict(),
                state,
                meta,
                keep=tcfg.keep_checkpoints,
                every=tcfg.checkpoint_every,
            )
        accelerator.wait_for_everyone()
        return path

    if accelerator.is_main_process:
        write_status(run_dir, "running", step)
    trackers = Trackers()  # train.loggers: only the main process logs
    if accelerator.is_main_process:
        trackers = build_trackers(tcfg.loggers, run_dir, run.name, "train", run_dir / METRICS_FILE, step)
        trackers.log_hparams(yaml.safe_load(dump_config(cfg)))
    bar = tqdm(
        total=tcfg.steps,
        initial=step,
        disable=not progress or not accelerator.is_main_process,
        desc=run.name,
        unit="step",
        dynamic_ncols=True,
        mininterval=1.0,
    )
    last_loss: float | None = None
    window_start, window_steps = time.perf_counter(), 0
    window_sums: dict[str, torch.Tensor] = {}  # loss terms summed on the device over the logging window
    ckpt_path = latest_checkpoint(run_dir)
    try:
        with signals_to_flag() as stop:
            batches = iter(loader)
            while step < tcfg.steps:
                batch = _to_device(next(batches), accelerator.device)
                out = policy(batch, generator=noise, shard=shard)
                here = not bool(torch.isfinite(out.total.detach()))
                # every process learns of a non-finite loss or a stop signal at the same step
                anywhere, signum = agree_across_processes(here, stop.signum, accelerator.device)
                if anywhere:
                    terms = {k: float(v.detach()) for k, v in out.terms.items()}
                    where = f" ({terms})" if here else f" on another process (here: {terms})"
                    raise NonFiniteLossError(
                        f"non-finite loss at step {step + 1}{where}; the run stopped and its last good "
                        f"checkpoint ({ckpt_path or 'none yet'}) is intact; lower train.lr or check the data"
                    )
                optimizer.zero_grad(set_to_none=True)
                accelerator.backward(out.total)
                grad_norm = None
                if tcfg.grad_clip is not None:
                    grad_norm = float(accelerator.clip_grad_norm_(policy.parameters(), tcfg.grad_clip))
                    if not math.isfinite(grad_norm):
                        raise NonFiniteLossError(
                            f"non-finite gradient norm at step {step + 1}; the run stopped and its last good "
                            f"checkpoint ({ckpt_path or 'none yet'}) is intact"
                        )
                lr = optimizer.param_groups[0]["lr"]  # the rate this step used
                optimizer.step()
                scheduler.step()
                step += 1
                attempt.step = step
                window_steps += 1
                for name, value in {
                    "loss": out.total,
                    **{f"loss/{k}": v for k, v in out.terms.items()},
                }.items():
                    window_sums[name] = window_sums.get(name, 0.0) + value.detach().float()
                bar.update(1)
                if step % tcfg.log_every == 0 or step == tcfg.steps:
                    elapsed = time.perf_counter() - window_start
                    sums = mean_across_processes(window_sums)  # the global batch's values
                    means = {k: v / window_steps for k, v in sums.items()}
                    last_loss = means["loss"]
                    scalars = {
                        **means,  # loss terms averaged over the steps since the previous line
                        "lr": lr,
                        "grad_norm": grad_norm,
                        "samples_per_s": window_steps * tcfg.batch_size / elapsed if elapsed > 0 else None,
                    }
                    trackers.log_scalars(step, scalars)  # jsonl adds the wall-clock "time"
                    bar.set_postfix(loss=f"{last_loss:.4f}", lr=f"{lr:.2e}")
                    window_start, window_steps, window_sums = time.perf_counter(), 0, {}
                saved_now = step % tcfg.checkpoint_every == 0 or step == tcfg.steps
                if saved_now:
                    ckpt_path = checkpoint_now()
                if accelerator.num_processes == 1:
                    signum = stop.signum  # one process: a signal that came during this step counts now
                if signum is not None and step < tcfg.steps:
                    if not saved_now:
                        ckpt_path = checkpoint_now()
                    if accelerator.is_main_process:
                        write_status(run_dir, "interrupted", step, f"{signal.Signals(signum).name}")
                    raise TrainingInterrupted(signum, step, ckpt_path)
    finally:
        bar.close()
        if accelerator.is_main_process:
            try:
                trackers.close()
            except Exception as exc:  # nor may a tracker's upload or flush (metrics.jsonl is written)
                log.warning("could not close the experiment trackers: %s", exc)
            try:
                plot_metrics(run_dir)
            except Exception as exc:  # a plot must never hide the run's own outcome
                log.warning("could not plot %s: %s", run_dir / METRICS_FILE, exc)
    if accelerator.is_main_process:
        write_status(run_dir, "finished", step)
    assert ckpt_path is not None
    return TrainResult(run_dir=run_dir, step=step, checkpoint=ckpt_path, final_loss=last_loss)
