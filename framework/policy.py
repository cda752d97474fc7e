"""The policy: the shared backbone plus one method, and the loss that combines them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from framework.core.keys import ACTION_IS_PAD, ACTIONS, EMBODIMENT_ID, IMAGE_MASK, IMAGES, INSTRUCTION, STATE
from framework.core.method import Method
from framework.core.shard import WHOLE_BATCH, BatchShard

if TYPE_CHECKING:
    from backbones.gr00t_n15.model import Gr00tN15
    from framework.config.schema import ExperimentConfig

ACTION_LOSS = "act"  # L_act, the flow-matching action loss (logged as loss/act)


@dataclass
class PolicyLoss:
    """Total loss and every term, for the optimizer and the metrics log.

    Attributes:
        total: Scalar ``L_act + sum(w_i * L_i)``.
        terms: Unweighted scalars by name: ``"act"`` (L_act) plus each auxiliary loss.
    """

    total: torch.Tensor
    terms: dict[str, torch.Tensor]


class Policy(nn.Module):
    """Backbone + method. Owns both so that one ``state_dict`` holds the whole model.

    State-dict keys are ``backbone.<official GR00T N1.5 keys>`` and ``method.<method keys>``.

    Args:
        backbone: The GR00T N1.5 backbone.
        method: The method contributing hook tokens and auxiliary losses.
        action_dim: Real action dimension of the policy embodiment (``<= max_action_dim``).
    """

    def __init__(self, backbone: Gr00tN15, method: Method, action_dim: int) -> None:
        super().__init__()
        self.backbone = backbone
        self.method = method
        self.action_dim = action_dim

    def forward(
        self,
        batch: dict[str, Any],
        generator: torch.Generator | None = None,
        shard: BatchShard = WHOLE_BATCH,
    ) -> PolicyLoss:
        """Training loss for one batch.

        Args:
            batch: ``images`` (B, V, 3, H, W) uint8, ``image_mask`` (B, V) bool, ``instruction`` (B str),
                ``state`` (B, S), ``actions`` (B, H, A), ``action_is_pad`` (B, H) bool,
                ``embodiment_id`` (B,), plus the method's extra keys.
            generator: Source of the flow-matching noise and times (None: the global RNG).
            shard: This process's rows of the global batch under data parallelism: the action loss draws
                its noise and times for the global batch and keeps these rows, and normalizes by the global
                mask count (:mod:`framework.core.shard`); the method's auxiliary losses get it too.

        Returns:
            The total loss and its terms.
        """
        hooks = self.method.hook_inputs(batch, training=True)
        vl = self.backbone.encode(batch[IMAGES], batch[INSTRUCTION], hooks, batch.get(IMAGE_MASK))
        action_loss = self.backbone.action_loss(
            vl, batch[STATE], batch[ACTIONS], batch[ACTION_IS_PAD], batch[EMBODIMENT_ID], generator, shard
        )
        terms = {ACTION_LOSS: action_loss}
        total = action_loss
        weights = self.method.loss_weights()
        for name, value in self.method.auxiliary_losses(batch, vl, hooks, shard).items():
            if name == ACTION_LOSS:
                raise ValueError(f"auxiliary loss name {ACTION_LOSS!r} is reserved for the action loss")
            terms[name] = value
            total = total + weights.get(name, 1.0) * value
        return PolicyLoss(total=total, terms=terms)

    @torch.no_grad()
    def predict_actions(
        self,
        batch: dict[str, Any],
        num_steps: int | None = None,
        generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
        return_traces: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, dict[str, torch.Tensor] | None]:
        """One action chunk per sample, in normalized action space.

        The VLM runs once; the action expert integrates ``num_steps`` Euler steps (default: the backbone's
        ``num_inference_steps``). Training-only modules of the method are not called (unless
        ``return_traces`` asks for the method's trace visualization).

        Args:
            batch: As in :meth:`forward`, without ``actions`` / ``action_is_pad`` / training-only keys.
            num_steps: Euler steps K.
            generator: Source of the initial noise.
            noise: ``(B, H, max_action_dim)`` initial noise overriding ``generator``.
            return_traces: Also return :meth:`framework.core.method.Method.predict_traces` of this VLM pass.

        Returns:
            ``(B, H, action_dim)`` normalized actions; with ``return_traces`` the pair ``(actions,
            {camera: (B, N, 2)} or None)``.
        """
        hooks = self.method.hook_inputs(batch, training=False)
        vl = self.backbone.encode(batch[IMAGES], batch[INSTRUCTION], hooks, batch.get(IMAGE_MASK))
        actions = self.backbone.sample_actions(
            vl,
            batch[STATE],
            batch[EMBODIMENT_ID],
            self.action_dim,
            num_steps=num_steps,
            generator=generator,
            noise=noise,
        )
        if not return_traces:
            return actions
        return actions, self.method.predict_traces(batch, vl)


def build_policy(config: ExperimentConfig, action_dim: int) -> Policy:
    """Build backbone and method from a resolved experiment config.

    Args:
        config: The run's config (``backbone`` and ``method`` are registered config instances).
        action_dim: Real action dimension of the training data.

    Returns:
        The policy, on CPU, in train mode.
    """
    backbone = config.backbone.build()  # type: ignore[attr-defined]
    method = config.method.build(backbone)  # type: ignore[attr-defined]
    return Policy(backbone, method, action_dim)
