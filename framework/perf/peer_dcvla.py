"""The dcvla side of ``dcvla bench peer``: dcvla's GR00T N1.5 backbone timed on request.

A long-lived worker process (``python -m framework.perf.peer_dcvla``) driven by
:mod:`framework.perf.peer` over JSON lines, the same protocol as the lerobot worker
``scripts/parity/peer_gr00t_n15.py``: ``setup`` (build at a size, reply with the prompt's token ids so
that the lerobot side gets the same sequence), ``time`` (K training steps or K action chunks, each
timed here) and ``quit``.

A training step is :meth:`~backbones.gr00t_n15.model.Gr00tN15.encode` (uint8 images and instruction
strings in: resize/normalization and tokenization are inside the timed step) and
:meth:`~backbones.gr00t_n15.model.Gr00tN15.action_loss`, backward, and the training loop's AdamW
(:func:`framework.training.loop.make_optimizer`, fused); an action chunk is
:meth:`~backbones.gr00t_n15.model.Gr00tN15.predict_actions` (the VLM once, K Euler steps) under
``torch.no_grad``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import sys
import time
import traceback
from typing import Any, TextIO

import torch

INSTRUCTION = "pick up the red block and put it in the bowl"  # one instruction for every row: no padding


class DcvlaSubject:
    """dcvla's backbone at one size, its optimizer and one fixed batch.

    Args:
        setup: The ``setup`` request: ``size``, ``batch``, ``views``, ``horizon``, ``max_state_dim``,
            ``max_action_dim``, ``state_dim``, ``action_dim``, ``embodiment_id``, ``num_steps``, ``seed``,
            ``precision``.
    """

    def __init__(self, setup: dict[str, Any]) -> None:
        from backbones.gr00t_n15.config import Gr00tN15Config
        from framework.config.schema import TrainConfig
        from framework.training.loop import make_optimizer

        torch.manual_seed(setup["seed"])
        config = Gr00tN15Config(
            size=setup["size"],
            tune_llm=True,
            tune_visual=True,
            action_horizon=setup["horizon"],
            num_inference_steps=setup["num_steps"],
            max_state_dim=setup["max_state_dim"],
            max_action_dim=setup["max_action_dim"],
            mask_vl_padding=False,  # the official behaviour (no padding in this batch either way)
            mask_padded_steps=False,
        )
        self.model = config.build()
        self.optimizer = make_optimizer(self.model, TrainConfig())  # type: ignore[arg-type]
        self.precision = setup["precision"]
        batch, views, side = setup["batch"], setup["views"], self.model.image_size
        gen = torch.Generator().manual_seed(setup["seed"] + 1)
        self.images = torch.randint(0, 256, (batch, views, 3, side, side), dtype=torch.uint8, generator=gen)
        self.instructions = [INSTRUCTION] * batch
        self.state = torch.randn(batch, setup["state_dim"], generator=gen)
        actions = torch.randn(batch, setup["horizon"], setup["action_dim"], generator=gen)
        self.actions = actions.clamp(-1, 1)
        self.action_is_pad = torch.zeros(batch, setup["horizon"], dtype=torch.bool)
        self.embodiment = torch.full((batch,), setup["embodiment_id"], dtype=torch.long)
        self.action_dim = setup["action_dim"]
        self.generator = torch.Generator().manual_seed(setup["seed"] + 2)
        prompt = self.model.prompt(self.instructions, views, self.model.tokens_per_image)
        self.input_ids = prompt.input_ids.tolist()
        self.image_token_index = self.model.prompt.image_token_id
        self.dims = dataclasses.asdict(self.model.dims)
        self.parameters = sum(p.numel() for p in self.model.parameters())

    def autocast(self) -> contextlib.AbstractContextManager:
        """bf16 autocast for precision ``bf16`` (as accelerate's mixed precision), else nothing."""
        if self.precision == "bf16":
            return torch.autocast("cpu", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def train_step(self) -> None:
        """Forward (VLM + flow-matching loss), backward, AdamW step."""
        self.model.train()
        with self.autocast():
            vl = self.model.encode(self.images, self.instructions)
            loss = self.model.action_loss(
                vl, self.state, self.actions, self.action_is_pad, self.embodiment, self.generator
            )
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()

    def chunk(self) -> torch.Tensor:
        """One action chunk ``(B, H, A)``: the VLM once, then the Euler steps."""
        self.model.eval()
        with torch.no_grad(), self.autocast():
            return self.model.predict_actions(
                self.images, self.instructions, self.state, self.embodiment, self.action_dim
            )


def handle(request: dict[str, Any], state: dict[str, Any]) -> dict[str, Any] | None:
    """Answer one request (None: quit); see the module docstring."""
    cmd = request.get("cmd")
    if cmd == "quit":
        return None
    if cmd == "setup":
        torch.set_num_threads(int(request["threads"]))
        state["subject"] = None
        subject = state["subject"] = DcvlaSubject(request)
        return {
            "ready": True,
            "side": "dcvla",
            "parameters": subject.parameters,
            "threads": torch.get_num_threads(),
            "versions": {"torch": torch.__version__, "python": sys.version.split()[0]},
            "dims": subject.dims,
            "input_ids": subject.input_ids,
            "image_token_index": subject.image_token_index,
        }
    if cmd == "time":
        subject = state.get("subject")
        if subject is None:
            return {"error": "'time' before 'setup'"}
        work = {"train": subject.train_step, "chunk": subject.chunk}.get(request.get("figure"))
        if work is None:
            return {"error": f"unknown figure {request.get('figure')!r} (expected 'train' or 'chunk')"}
        times = []
        for _ in range(int(request["iters"])):
            start = time.perf_counter()
            work()
            times.append(time.perf_counter() - start)
        return {"times_s": times}
    return {"error": f"unknown cmd {cmd!r} (expected setup, time or quit)"}


def serve(lines: TextIO, replies: TextIO) -> None:
    """Answer each JSON line of ``lines`` with one JSON line on ``replies`` until ``quit`` or the end."""
    state: dict[str, Any] = {}
    for line in lines:
        if not line.strip():
            continue
        try:
            reply = handle(json.loads(line), state)
        except Exception as exc:  # reported to the driver, which quotes this process's stderr
            traceback.print_exc()
            reply = {"error": f"{type(exc).__name__}: {exc}"}
        if reply is None:
            break
        replies.write(json.dumps(reply) + "\n")
        replies.flush()


def main() -> int:
    """Serve stdin; logging and prints go to stderr, replies to the original stdout."""
    replies = sys.stdout
    sys.stdout = sys.stderr
    serve(sys.stdin, replies)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
