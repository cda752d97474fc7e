"""The flow-matching action expert of GR00T N1.5 (``action_head``).

``sa_embs = [state (1), future tokens (F), noisy action tokens (H)]`` go through the DiT, which
cross-attends to the VL tokens after ``vlln`` and the VL self-attention; the last ``H`` outputs are decoded
into velocities. Training: ``u ~ Beta(1.5, 1)``, ``tau = (0.999 - u) / 0.999``,
``x_tau = (1 - tau) noise + tau action``, target ``action - noise``, timestep ``int(tau * 1000)``, masked MSE.
Inference: ``K`` Euler steps from ``N(0, I)`` at timesteps ``int(k / K * 1000)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from backbones.gr00t_n15.dims import Gr00tN15Dims
from backbones.gr00t_n15.dit import DiT, KeyValue, SelfAttentionTransformer
from framework.core.shard import WHOLE_BATCH, BatchShard

NOISE_BETA_ALPHA = 1.5  # u ~ Beta(alpha, 1)
NOISE_S = 0.999  # tau = (s - u) / s
NUM_TIMESTEP_BUCKETS = 1000  # discrete timesteps int(tau * 1000)


class CategorySpecificLinear(nn.Module):
    """One linear layer per embodiment: ``W`` ``(E, in, out)``, ``b`` ``(E, out)``.

    Args:
        num_categories: Embodiment slots ``E``.
        input_dim: Input width.
        output_dim: Output width.
        init_std: Std of the normal init of ``W``; None: ``1 / sqrt(input_dim)`` (fan-in scaling).
    """

    def __init__(self, num_categories: int, input_dim: int, output_dim: int, init_std: float | None) -> None:
        super().__init__()
        std = input_dim**-0.5 if init_std is None else init_std
        self.W = nn.Parameter(std * torch.randn(num_categories, input_dim, output_dim))
        self.b = nn.Parameter(torch.zeros(num_categories, output_dim))

    def forward(self, x: torch.Tensor, category: torch.Tensor) -> torch.Tensor:
        """``x`` ``(B, T, in)``, ``category`` ``(B,)`` long -> ``(B, T, out)``."""
        if category.device.type == "cpu" and bool((category == category[0]).all()):
            # One embodiment in the batch (checked without a device sync on CPU): a single matmul instead of
            # gathering (and casting, and scattering the gradient of) one weight copy per sample.
            c = int(category[0])
            return torch.matmul(x, self.W[c]) + self.b[c]
        return torch.bmm(x, self.W[category]) + self.b[category][:, None]


class CategorySpecificMLP(nn.Module):
    """``layer2(ReLU(layer1(x)))`` with embodiment-specific layers."""

    def __init__(
        self, num_categories: int, input_dim: int, hidden_dim: int, output_dim: int, init_std: float | None
    ) -> None:
        super().__init__()
        self.layer1 = CategorySpecificLinear(num_categories, input_dim, hidden_dim, init_std)
        self.layer2 = CategorySpecificLinear(num_categories, hidden_dim, output_dim, init_std)

    def forward(self, x: torch.Tensor, category: torch.Tensor) -> torch.Tensor:
        """``(B, T, in), (B,) -> (B, T, out)``."""
        return self.layer2(F.relu(self.layer1(x, category)), category)


def sinusoidal_encoding(timesteps: torch.Tensor, dim: int) -> torch.Tensor:
    """``[sin, cos]`` encoding with frequencies ``exp(-i ln(1e4) / (dim/2))``.

    Args:
        timesteps: ``(B, T)`` values.
        dim: Output width (even).

    Returns:
        ``(B, T, dim)`` float32.
    """
    half = dim // 2
    freqs = torch.exp(
        -torch.arange(half, dtype=torch.float32, device=timesteps.device) * (math.log(10000.0) / half)
    )
    args = timesteps.float()[..., None] * freqs
    return torch.cat([torch.sin(args), torch.cos(args)], dim=-1)


class MultiEmbodimentActionEncoder(nn.Module):
    """Noisy actions + timestep -> action tokens: ``W3(swish(W2([W1(a), enc(t)])))``."""

    def __init__(
        self, action_dim: int, hidden_size: int, num_embodiments: int, init_std: float | None
    ) -> None:
        super().__init__()
        self.hidden_size = hidden_size
        self.W1 = CategorySpecificLinear(num_embodiments, action_dim, hidden_size, init_std)
        self.W2 = CategorySpecificLinear(num_embodiments, 2 * hidden_size, hidden_size, init_std)
        self.W3 = CategorySpecificLinear(num_embodiments, hidden_size, hidden_size, init_std)

    def forward(self, actions: torch.Tensor, timesteps: torch.Tensor, category: torch.Tensor) -> torch.Tensor:
        """``actions`` ``(B, H, A)``, ``timesteps`` ``(B,)`` long, ``category`` ``(B,)`` -> ``(B, H, w)``."""
        features = self.W1(actions, category)
        tau = sinusoidal_encoding(timesteps[:, None].expand(-1, actions.shape[1]), self.hidden_size)
        x = torch.cat([features, tau.to(features.dtype)], dim=-1)
        return self.W3(F.silu(self.W2(x, category)), category)


def sample_tau(
    batch: int, device: torch.device, generator: torch.Generator | None, shard: BatchShard = WHOLE_BATCH
) -> torch.Tensor:
    """Flow-matching times ``tau = (s - u) / s`` with ``u ~ Beta(1.5, 1)`` (exact inverse CDF ``U^(1/1.5)``).

    Args:
        batch: Number of samples ``B`` (of this process).
        device: Output device.
        generator: Source of randomness (None: the global torch RNG).
        shard: This process's rows of the global batch (the uniforms are drawn for the global batch).

    Returns:
        ``(B,)`` float32 in ``[-0.001, 1]`` (``tau = 1`` is clean data).
    """
    uniform = shard.rand(batch, generator, device)
    u = uniform.to(device).pow(1.0 / NOISE_BETA_ALPHA)
    return (NOISE_S - u) / NOISE_S


class FlowmatchingActionHead(nn.Module):
    """``action_head``: encoders, future tokens, position embedding, vlln, VL self-attention, DiT.

    Args:
        dims: Resolved dimensions.
        max_state_dim: Padded state width.
        max_action_dim: Padded action width.
        mask_vl_padding: Mask padded VL tokens in the VL self-attention and the DiT cross-attention.
    """

    def __init__(
        self, dims: Gr00tN15Dims, max_state_dim: int, max_action_dim: int, mask_vl_padding: bool
    ) -> None:
        super().__init__()
        width = dims.input_embedding_dim
        embodiments = dims.max_num_embodiments
        self.mask_vl_padding = mask_vl_padding
        self.max_action_dim = max_action_dim
        self.model = DiT(
            heads=dims.dit_heads,
            head_dim=dims.dit_head_dim,
            output_dim=dims.action_hidden_size,
            num_layers=dims.dit_layers,
            cross_attention_dim=dims.llm_hidden,
            dropout=dims.dropout,
        )
        init = dims.projector_init_std
        self.state_encoder = CategorySpecificMLP(
            embodiments, max_state_dim, dims.action_hidden_size, width, init
        )
        self.action_encoder = MultiEmbodimentActionEncoder(max_action_dim, width, embodiments, init)
        self.action_decoder = CategorySpecificMLP(
            embodiments, dims.action_hidden_size, dims.action_hidden_size, max_action_dim, init
        )
        self.future_tokens = nn.Embedding(dims.num_future_tokens, width)
        nn.init.normal_(self.future_tokens.weight, mean=0.0, std=0.02)
        self.vlln = nn.LayerNorm(dims.llm_hidden)
        self.vl_self_attention = SelfAttentionTransformer(
            dims.vl_heads, dims.vl_head_dim, dims.vl_layers, dropout=dims.dropout
        )
        self.position_embedding = nn.Embedding(dims.max_seq_len, width)
        nn.init.normal_(self.position_embedding.weight, mean=0.0, std=0.02)

    def process_vl(
        self, tokens: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``vlln`` and the VL self-attention over ``[phi, psi, z]``.

        Args:
            tokens: ``(B, S, D)`` VLM tokens.
            mask: ``(B, S)`` bool, True for real tokens.

        Returns:
            ``(B, S, D)`` conditioning tokens and the key mask for the DiT (None when not masking).
        """
        key_mask = mask if self.mask_vl_padding else None
        return self.vl_self_attention(self.vlln(tokens), key_mask), key_mask

    def velocity(
        self,
        vl_tokens: torch.Tensor,
        vl_mask: torch.Tensor | None,
        state_features: torch.Tensor,
        noisy_actions: torch.Tensor,
        timestep: torch.Tensor,
        embodiment_id: torch.Tensor,
        context_kv: Sequence[KeyValue] | None = None,
    ) -> torch.Tensor:
        """Predicted velocity of the noisy action chunk.

        Args:
            vl_tokens: ``(B, S, D)`` output of :meth:`process_vl`.
            vl_mask: ``(B, S)`` bool key mask or None.
            state_features: ``(B, 1, w)`` encoded state.
            noisy_actions: ``(B, H, max_action_dim)``.
            timestep: ``(B,)`` long discrete timesteps.
            embodiment_id: ``(B,)`` long.
            context_kv: ``self.model.project_context(vl_tokens)``, computed once for several calls with
                the same ``vl_tokens`` (:meth:`sample`'s steps); None: the DiT projects them.

        Returns:
            ``(B, H, max_action_dim)``.
        """
        horizon = noisy_actions.shape[1]
        noisy_actions = noisy_actions.to(self.action_encoder.W1.W.dtype)
        action_features = self.action_encoder(noisy_actions, timestep, embodiment_id)
        positions = torch.arange(horizon, device=noisy_actions.device)
        action_features = action_features + self.position_embedding(positions)[None].to(action_features.dtype)
        future = self.future_tokens.weight[None].expand(noisy_actions.shape[0], -1, -1)
        sa_embs = torch.cat([state_features, future.to(state_features.dtype), action_features], dim=1)
        out = self.model(sa_embs, vl_tokens, timestep, vl_mask, context_kv=context_kv)
        return self.action_decoder(out, embodiment_id)[:, -horizon:]

    def loss(
        self,
        vl_tokens: torch.Tensor,
        vl_mask: torch.Tensor,
        state: torch.Tensor,
        actions: torch.Tensor,
        loss_mask: torch.Tensor,
        embodiment_id: torch.Tensor,
        generator: torch.Generator | None = None,
        shard: BatchShard = WHOLE_BATCH,
    ) -> torch.Tensor:
        """Masked flow-matching MSE.

        Args:
            vl_tokens: ``(B, S, D)`` VLM tokens ``[phi, psi, z]``.
            vl_mask: ``(B, S)`` bool.
            state: ``(B, 1, max_state_dim)`` padded state.
            actions: ``(B, H, max_action_dim)`` padded clean actions.
            loss_mask: ``(B, H, max_action_dim)`` float, 1 on real steps and dims.
            embodiment_id: ``(B,)`` long.
            generator: Source of the noise and times (None: global RNG).
            shard: This process's rows of the global batch: the noise and times are drawn for the global
                batch and the mask count summed over it (:class:`~framework.core.shard.BatchShard`).

        Returns:
            Scalar ``sum(sq_err * mask) / mask.sum()`` (under several processes, this process's share of
            the global batch's value: their mean is it).
        """
        tokens, key_mask = self.process_vl(vl_tokens, vl_mask)
        state_features = self.state_encoder(state, embodiment_id)
        device = actions.device
        noise = shard.randn(tuple(actions.shape), generator, device).to(device=device, dtype=actions.dtype)
        tau = sample_tau(actions.shape[0], device, generator, shard).to(actions.dtype)[:, None, None]
        noisy = (1 - tau) * noise + tau * actions
        target = actions - noise
        timestep = (tau[:, 0, 0] * NUM_TIMESTEP_BUCKETS).long()
        pred = self.velocity(tokens, key_mask, state_features, noisy, timestep, embodiment_id)
        sq_err = (pred.float() - target.float()).pow(2) * loss_mask
        return shard.masked_mean(sq_err.sum(), loss_mask.sum())

    def sample(
        self,
        vl_tokens: torch.Tensor,
        vl_mask: torch.Tensor,
        state: torch.Tensor,
        embodiment_id: torch.Tensor,
        horizon: int,
        num_steps: int,
        noise: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Euler integration of the learned velocity field from ``N(0, I)``.

        Args:
            vl_tokens: ``(B, S, D)`` VLM tokens (used as given).
            vl_mask: ``(B, S)`` bool.
            state: ``(B, 1, max_state_dim)`` padded state.
            embodiment_id: ``(B,)`` long.
            horizon: Chunk length ``H``.
            num_steps: Euler steps ``K``.
            noise: ``(B, H, max_action_dim)`` initial sample (None: drawn from ``generator``).
            generator: Source of the initial noise (None: global RNG).

        Returns:
            ``(B, H, max_action_dim)`` actions (normalized space).
        """
        tokens, key_mask = self.process_vl(vl_tokens, vl_mask)
        state_features = self.state_encoder(state, embodiment_id)
        batch, device = vl_tokens.shape[0], vl_tokens.device
        if noise is None:
            noise = torch.randn(
                (batch, horizon, self.max_action_dim),
                generator=generator,
                device=generator.device if generator else device,
            )
        actions = noise.to(device=device, dtype=torch.float32)  # integrate in fp32 (also under autocast)
        context_kv = self.model.project_context(tokens)  # the VL tokens' keys/values, shared by the steps
        for k in range(num_steps):
            t = int(k / num_steps * NUM_TIMESTEP_BUCKETS)
            timestep = torch.full((batch,), t, dtype=torch.long, device=device)
            v = self.velocity(tokens, key_mask, state_features, actions, timestep, embodiment_id, context_kv)
            actions = actions + v.float() / num_steps
        return actions
