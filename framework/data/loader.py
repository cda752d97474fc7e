"""Batching of training samples: ``collate`` and ``make_dataloader``.

With worker processes, a :class:`~framework.core.errors.DcvlaError` raised while loading a sample (e.g. a
``DatasetError`` naming a truncated video and its episode) is carried to the main process as a value
and raised there as itself: torch would otherwise turn it into a ``RuntimeError`` holding the worker's
traceback text.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from framework.core.errors import DcvlaError


def collate(samples: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Stack a list of sample dicts into a batch.

    Tensors are stacked along a new first dimension (B, ...); strings become a list of B strings; Python
    numbers become a tensor (B,). Every sample must have the same keys.

    Args:
        samples: B sample dicts (see :mod:`framework.data.samples`).

    Returns:
        The batch dict.
    """
    if not samples:
        raise ValueError("cannot collate an empty list of samples")
    keys = list(samples[0])
    for i, sample in enumerate(samples[1:], start=1):
        if list(sample) != keys:
            raise ValueError(f"sample {i} has keys {sorted(sample)}, sample 0 has {sorted(keys)}")
    batch: dict[str, Any] = {}
    for key in keys:
        values = [s[key] for s in samples]
        first = values[0]
        if isinstance(first, torch.Tensor):
            if all(v.device.type == "cpu" and not v.requires_grad for v in values):
                # numpy copies on one thread: torch's intra-op threads stall on busy cores for small copies
                batch[key] = torch.from_numpy(np.stack([v.numpy() for v in values]))
            else:
                batch[key] = torch.stack(values)
        elif isinstance(first, str):
            batch[key] = list(values)
        elif isinstance(first, bool | int | float):
            batch[key] = torch.tensor(values)
        else:
            raise TypeError(f"cannot collate {key!r} of type {type(first).__name__}")
    return batch


class _WorkerFailure:
    """A DcvlaError raised in a worker process, sent to the main process in place of a batch."""

    def __init__(self, error: DcvlaError) -> None:
        self.error = error


class _CarryErrors(Dataset):
    """Wraps a dataset so that a DcvlaError while loading a sample becomes a :class:`_WorkerFailure`."""

    def __init__(self, samples: Dataset) -> None:
        self.samples = samples

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> Any:
        try:
            return self.samples[index]
        except DcvlaError as exc:
            return _WorkerFailure(exc)


def _collate_carrying(samples: Sequence[Any]) -> Any:
    failure = next((s for s in samples if isinstance(s, _WorkerFailure)), None)
    return failure if failure is not None else collate(samples)


class _RaisingLoader(DataLoader):
    """A DataLoader over :class:`_CarryErrors` that raises a worker's DcvlaError in the main process."""

    def __iter__(self) -> Iterator[Any]:
        for batch in super().__iter__():
            if isinstance(batch, _WorkerFailure):
                raise batch.error
            yield batch


WORKER_SIGTERM_GRACE_S = 120
"""Seconds a DataLoader worker outlives a SIGTERM from outside while its main process checkpoints."""


def _serve_sigterm(main_pid: int) -> None:
    """A worker's SIGTERM, received by sender: the main process's ends the worker, any other one is deferred.

    SLURM's time limit and ``pkill -f`` signal every process, the workers too. A worker that died of it
    at once made torch raise "DataLoader worker (pid ...) is killed by signal: Terminated" in the main
    process, before the main process's own SIGTERM handler could write its checkpoint. Deferred, the worker
    keeps serving batches; the main process finishes its step, checkpoints and shuts the worker down. At the
    interpreter's exit that shutdown is multiprocessing's SIGTERM, sent by the main process, which ends the
    worker at once. An alarm (its default action ends the process) ends a worker whose main process never
    does, ``WORKER_SIGTERM_GRACE_S`` after the first deferred signal.

    Args:
        main_pid: The main process's pid (the worker's parent).
    """
    deferred = False
    while True:
        sender = signal.sigwaitinfo({signal.SIGTERM}).si_pid
        if sender == main_pid:
            os._exit(128 + signal.SIGTERM)
        if not deferred:
            signal.alarm(WORKER_SIGTERM_GRACE_S)
            deferred = True


def _only_thread() -> bool:
    """Whether this process has a single thread (Linux: one entry in /proc/self/task)."""
    try:
        return len(os.listdir("/proc/self/task")) == 1
    except OSError:
        return False


def _worker_init(_: int) -> None:
    torch.set_num_threads(1)  # workers decode and index; one thread each avoids oversubscribing the cores
    # Ctrl-C and `kill -- -PGID` signal the whole process group: the main process turns SIGINT/SIGTERM into
    # a checkpoint-and-exit, so the workers must keep serving batches until the main process shuts them
    # down rather than die mid-batch. Their own process group keeps those signals away; SIGINT is also
    # ignored when sent otherwise, and a SIGTERM sent to the worker itself (SLURM, pkill) is deferred where
    # the worker can tell who sent it: Linux, a forked worker (torch's default there), whose only thread
    # blocks SIGTERM for the waiting thread. Elsewhere (spawned workers start with native threads that
    # would still take the signal) it ends the worker as before.
    os.setpgrp()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "sigwaitinfo") and _only_thread():
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})  # threads started later inherit it
        threading.Thread(target=_serve_sigterm, args=(os.getppid(),), name="sigterm", daemon=True).start()


def make_dataloader(
    samples: Dataset,
    batch_size: int,
    sampler: Sampler[int] | None = None,
    num_workers: int = 0,
    prefetch_factor: int = 2,
    seed: int | None = None,
    drop_last: bool = False,
) -> DataLoader:
    """A DataLoader over training samples.

    Args:
        samples: The dataset (e.g. :class:`~framework.data.samples.TrainingSamples`).
        batch_size: Samples per batch.
        sampler: Order of the sample indices (the training loop passes its resumable sampler);
            None: sequential order.
        num_workers: Worker processes (0: load in the main process). Workers are persistent.
        prefetch_factor: Batches prefetched per worker (used when num_workers > 0).
        seed: Seeds the workers' base seed (None: torch's default).
        drop_last: Drop a last incomplete batch.

    Returns:
        A DataLoader yielding :func:`collate` batches; memory is pinned only when CUDA is available. With
        workers, a DcvlaError of a worker is raised as itself by the main process's iteration.
    """
    kwargs: dict[str, Any] = {}
    loader_class, collate_fn = DataLoader, collate
    if num_workers > 0:
        kwargs.update(persistent_workers=True, prefetch_factor=prefetch_factor, worker_init_fn=_worker_init)
        loader_class, collate_fn, samples = _RaisingLoader, _collate_carrying, _CarryErrors(samples)
    if seed is not None:
        kwargs["generator"] = torch.Generator().manual_seed(seed)
    return loader_class(
        samples,
        batch_size=batch_size,
        sampler=sampler,
        shuffle=False,
        num_workers=num_workers,
        collate_fn=collate_fn,
        pin_memory=torch.cuda.is_available(),
        drop_last=drop_last,
        **kwargs,
    )
