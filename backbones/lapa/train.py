"""A small LAQ training loop (no CLI wiring): pixel-MSE reconstruction of the next frame.

The official LAQ trains with lr 1e-4, batch 64 and 100k steps on frame pairs 30 frames apart; this loop
takes any iterable of ``(frame_t, frame_next)`` uint8 batches and re-seeds unused codebook entries on the
official schedule (:func:`replace_codes_now`, ``LatentActionPretraining/LAPA`` @ 46aca51).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

import torch

from backbones.lapa.laq import LatentActionQuantizer
from framework.core.errors import InvalidInputError

OPTIM_BETAS = (0.9, 0.99)  # the official LAQ trainer's Adam betas


def replace_codes_now(step: int) -> bool:
    """The official codebook-replacement schedule, on the official 0-based step counter.

    Args:
        step: Optimizer steps taken before the current batch (0, 1, 2, ...).

    Returns:
        True at 10, 20, ..., 90, then 100, 200, ..., 900, then 1000, 1500, ..., 4500: in 1-based terms with
        the 11th, 21st, ... batch; never at step 0 or from step 5000 on.
    """
    if step <= 0:
        return False
    return (
        (step % 10 == 0 and step < 100)
        or (step % 100 == 0 and step < 1000)
        or (step % 500 == 0 and step < 5000)
    )


@dataclass
class LAQTrainLog:
    """Per-step history of :func:`train_laq`.

    Attributes:
        recon_loss: Pixel MSE of each step.
        perplexity: Codebook perplexity of each step's batch.
        replaced: ``(1-based step, entries replaced)`` at each codebook replacement.
    """

    recon_loss: list[float] = field(default_factory=list)
    perplexity: list[float] = field(default_factory=list)
    replaced: list[tuple[int, int]] = field(default_factory=list)


def _batches(frame_pairs: Iterable[tuple[torch.Tensor, torch.Tensor]]) -> Iterator[tuple[torch.Tensor, ...]]:
    """Yield the pairs forever: re-iterate a re-iterable (list, DataLoader); an exhausted iterator raises."""
    while True:
        seen = False
        for pair in frame_pairs:
            seen = True
            yield pair
        if not seen:
            raise InvalidInputError("train_laq: the frame-pair iterable yielded no batch")


def laq_optimizer(
    model: LatentActionQuantizer, lr: float = 1e-4, weight_decay: float = 0.0
) -> torch.optim.Optimizer:
    """AdamW over the LAQ's trainable parameters (what :func:`train_laq` builds by default).

    The official trainer's optimizer: betas ``(0.9, 0.99)``, eps 1e-8; with its weight decay of 0 that is
    Adam (AdamW with ``weight_decay=0`` is the same update).

    Args:
        model: The LAQ.
        lr: Learning rate.
        weight_decay: Weight decay.
    """
    return torch.optim.AdamW(
        [p for p in model.parameters() if p.requires_grad],
        lr=lr,
        betas=OPTIM_BETAS,
        eps=1e-8,
        weight_decay=weight_decay,
    )


def train_laq(
    model: LatentActionQuantizer,
    frame_pairs: Iterable[tuple[torch.Tensor, torch.Tensor]],
    steps: int,
    lr: float = 1e-4,
    weight_decay: float = 0.0,
    grad_clip: float | None = 0.5,
    replace_codes: bool = True,
    replace_num_batches: int | None = None,
    on_step: Callable[[int, float], None] | None = None,
    optimizer: torch.optim.Optimizer | None = None,
    start_step: int = 0,
) -> LAQTrainLog:
    """Train the LAQ with AdamW on pixel reconstruction of the next frame.

    Args:
        model: A trainable (not frozen) LAQ; left in train mode.
        frame_pairs: Batches ``(frame_t, frame_next)``, each uint8 ``(B, 3, H, W)``; cycled if re-iterable.
        steps: Optimizer steps.
        lr: AdamW learning rate (official: 1e-4).
        weight_decay: AdamW weight decay.
        grad_clip: Global gradient-norm clip (None: off; official trainer default: 0.5).
        replace_codes: Re-seed unused codebook entries on :func:`replace_codes_now`'s schedule.
        replace_num_batches: Usage-count normaliser passed to ``NSVQ.replace_unused_codes`` (None: that
            step's batch size, as the official code passes).
        on_step: Called as ``on_step(step, recon_loss)`` after each step (1-based).
        optimizer: The optimizer to step (default: a new :func:`laq_optimizer`); pass one to resume.
        start_step: Steps already taken (resume): trains steps ``start_step + 1 .. steps``.

    Returns:
        The per-step history.

    Raises:
        InvalidInputError: The model is frozen, or the iterable is empty.
    """
    if model.frozen or not any(p.requires_grad for p in model.parameters()):
        raise InvalidInputError("train_laq: the LAQ is frozen (frozen: true); nothing to train")
    model.train()
    params = [p for p in model.parameters() if p.requires_grad]
    optim = optimizer if optimizer is not None else laq_optimizer(model, lr, weight_decay)
    log = LAQTrainLog()
    batches = _batches(frame_pairs)
    for step in range(start_step + 1, steps + 1):
        frame_t, frame_next = next(batches)
        out = model(frame_t, frame_next)
        optim.zero_grad(set_to_none=True)
        out.loss.backward()
        if grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(params, grad_clip)
        optim.step()
        if replace_codes and replace_codes_now(step - 1):
            norm = replace_num_batches if replace_num_batches is not None else int(frame_t.shape[0])
            log.replaced.append((step, model.vq.replace_unused_codes(norm)))
        loss = float(out.recon_loss.detach())
        log.recon_loss.append(loss)
        log.perplexity.append(float(out.perplexity))
        if on_step is not None:
            on_step(step, loss)
    return log
