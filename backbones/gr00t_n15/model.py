"""``Gr00tN15``: the shared backbone (Eagle VLM + flow-matching action expert) with the method hooks.

The VLM runs once per action chunk (:meth:`Gr00tN15.encode`); the action expert then either computes the
training loss (:meth:`Gr00tN15.action_loss`) or integrates ``K`` Euler steps
(:meth:`Gr00tN15.sample_actions`) on that one :class:`~framework.core.hooks.BackboneOutput`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from backbones.gr00t_n15.action_head import FlowmatchingActionHead
from backbones.gr00t_n15.config import Gr00tN15Config
from backbones.gr00t_n15.dims import Gr00tN15Dims, resolve_dims
from backbones.gr00t_n15.prompt import PromptBuilder
from backbones.gr00t_n15.tokenizer import load_tokenizer
from backbones.gr00t_n15.vlm import EagleBackbone, preprocess_images
from framework.core.errors import InvalidInputError
from framework.core.hooks import BackboneOutput, HookInputs
from framework.core.shard import WHOLE_BATCH, BatchShard


class Gr00tN15(nn.Module):
    """GR00T N1.5 with the official module names (state-dict keys ``backbone.*`` and ``action_head.*``).

    Args:
        config: The backbone config (size preset, freezing flags, padded widths, ...).

    Attributes:
        config: The config it was built from.
        dims: The resolved dimensions.
        hidden_size: ``D``, the VLM width; hook tokens must have this width.
        image_size: Square input resolution of the vision tower.
        tokens_per_image: LLM tokens per camera view.
        tokenizer: The prompt tokenizer.
    """

    def __init__(self, config: Gr00tN15Config) -> None:
        super().__init__()
        self.config = config
        self.dims: Gr00tN15Dims = resolve_dims(config)
        self.tokenizer = load_tokenizer(config.tokenizer)
        if len(self.tokenizer) > self.dims.vocab_size:
            raise InvalidInputError(
                f"tokenizer {config.tokenizer or '(offline)'} has {len(self.tokenizer)} tokens but the "
                f"{config.size!r} LLM embeds only {self.dims.vocab_size}"
            )
        self.prompt = PromptBuilder(self.tokenizer)
        self.hidden_size = self.dims.llm_hidden
        self.image_size = self.dims.image_size
        self.tokens_per_image = self.dims.tokens_per_image
        self.backbone = EagleBackbone(self.dims, config.attn_implementation)
        self.action_head = FlowmatchingActionHead(
            self.dims, config.max_state_dim, config.max_action_dim, config.vl_padding_masked()
        )
        self.set_trainable_parameters()

    # ----------------------------------------------------------------------------------------------------
    # Freezing
    # ----------------------------------------------------------------------------------------------------
    def frozen_modules(self) -> list[nn.Module]:
        """Modules frozen by the ``tune_*`` flags (kept in eval mode while training)."""
        eagle, head, cfg = self.backbone.eagle_model, self.action_head, self.config
        modules: list[nn.Module] = []
        if not cfg.tune_llm:
            modules.append(eagle.language_model)
        if not cfg.tune_visual:
            modules += [eagle.vision_model, eagle.mlp1]
        if not cfg.tune_projector:
            modules += [head.state_encoder, head.action_encoder, head.action_decoder, head.position_embedding]
        if not cfg.tune_diffusion_model:
            modules.append(head.model)
        return modules

    def set_trainable_parameters(self) -> None:
        """Apply the freezing flags: ``requires_grad`` False on every frozen module, True elsewhere."""
        self.requires_grad_(True)
        for module in self.frozen_modules():
            module.requires_grad_(False)

    def train(self, mode: bool = True) -> Gr00tN15:
        """Set train/eval mode; frozen modules always stay in eval mode (no dropout)."""
        super().train(mode)
        if mode:
            for module in self.frozen_modules():
                module.eval()
        return self

    def _frozen_to_eval(self) -> None:
        if self.training:
            for module in self.frozen_modules():
                if module.training:
                    module.eval()

    # ----------------------------------------------------------------------------------------------------
    # VLM
    # ----------------------------------------------------------------------------------------------------
    def encode(
        self,
        images: torch.Tensor,
        instructions: list[str],
        hooks: HookInputs | None = None,
        image_mask: torch.Tensor | None = None,
    ) -> BackboneOutput:
        """One VLM pass: image + language tokens, then the hook video and query tokens.

        Args:
            images: ``(B, V, 3, H, W)`` uint8 camera views (any ``H, W``: resized to :attr:`image_size`,
                SigLIP normalization mean = std = 0.5).
            instructions: ``B`` strings.
            hooks: Video tokens ``(B, Nv, D)`` and query tokens ``(B, Nq, D)`` with optional masks.
            image_mask: ``(B, V)`` bool, False for a missing view (its whole image block is masked out).

        Returns:
            phi ``(B, T, D)`` (image + language, left-padded), psi ``(B, Nv, D)``, z ``(B, Nq, D)`` and
            their bool masks; states at masked positions are exactly zero.
        """
        if images.ndim != 5 or images.shape[2] != 3:
            raise ValueError(f"images must be (B, V, 3, H, W), got {tuple(images.shape)}")
        batch, views = images.shape[:2]
        if len(instructions) != batch:
            raise ValueError(f"{len(instructions)} instructions for a batch of {batch}")
        self._frozen_to_eval()
        eagle = self.backbone.eagle_model
        device = images.device
        embed = eagle.language_model.get_input_embeddings()

        pixels = preprocess_images(images.flatten(0, 1), self.image_size, embed.weight.dtype)
        image_tokens = eagle.extract_feature(pixels)  # (B*V, N, D)
        prompt = self.prompt(list(instructions), views, self.tokens_per_image)
        input_ids = prompt.input_ids.to(device)
        text_mask = prompt.attention_mask.to(device)
        if image_mask is not None:
            if image_mask.shape != (batch, views):
                raise ValueError(f"image_mask must be {(batch, views)}, got {tuple(image_mask.shape)}")
            view_index = prompt.view_index.to(device)
            view_ok = torch.gather(image_mask.to(device, torch.bool), 1, view_index.clamp(min=0))
            text_mask = text_mask & (view_ok | (view_index < 0))
        embeds = embed(input_ids)
        positions = prompt.image_positions.to(device)[..., None]
        embeds = embeds.masked_scatter(positions, image_tokens.to(embeds.dtype))
        embeds = self.backbone.eagle_linear(embeds)

        hooks = hooks or HookInputs()
        video, video_mask = self._hook_tokens(hooks.video_tokens, hooks.video_mask, batch, "video", embeds)
        query, query_mask = self._hook_tokens(hooks.query_tokens, hooks.query_mask, batch, "query", embeds)
        sequence = torch.cat([embeds, video, query], dim=1)
        mask = torch.cat([text_mask, video_mask, query_mask], dim=1)
        hidden = eagle.run_llm(sequence, mask)
        t, nv = embeds.shape[1], video.shape[1]
        return BackboneOutput(
            phi=hidden[:, :t],
            phi_mask=text_mask,
            psi=hidden[:, t : t + nv],
            psi_mask=video_mask,
            z=hidden[:, t + nv :],
            z_mask=query_mask,
        )

    def _hook_tokens(
        self,
        tokens: torch.Tensor | None,
        mask: torch.Tensor | None,
        batch: int,
        name: str,
        like: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if tokens is None:
            empty = like.new_zeros(batch, 0, self.hidden_size)
            return empty, torch.zeros(batch, 0, dtype=torch.bool, device=like.device)
        if tokens.ndim != 3 or tokens.shape[0] != batch or tokens.shape[2] != self.hidden_size:
            raise ValueError(
                f"{name}_tokens must be (B={batch}, N, D={self.hidden_size}), got {tuple(tokens.shape)}"
            )
        if mask is None:
            mask = torch.ones(tokens.shape[:2], dtype=torch.bool, device=like.device)
        elif mask.shape != tokens.shape[:2]:
            raise ValueError(f"{name}_mask must be {tuple(tokens.shape[:2])}, got {tuple(mask.shape)}")
        return tokens.to(like.dtype), mask.to(like.device, torch.bool)

    # ----------------------------------------------------------------------------------------------------
    # Action expert
    # ----------------------------------------------------------------------------------------------------
    def _pad_state(self, state: torch.Tensor) -> torch.Tensor:
        if state.ndim != 2 or state.shape[1] > self.config.max_state_dim:
            raise ValueError(
                f"state must be (B, S) with S <= max_state_dim={self.config.max_state_dim}, "
                f"got {tuple(state.shape)}"
            )
        padded = F.pad(state, (0, self.config.max_state_dim - state.shape[1]))
        return padded[:, None].to(self.action_head.state_encoder.layer1.W.dtype)

    def action_loss(
        self,
        vl: BackboneOutput,
        state: torch.Tensor,
        actions: torch.Tensor,
        action_is_pad: torch.Tensor,
        embodiment_id: torch.Tensor,
        generator: torch.Generator | None = None,
        shard: BatchShard = WHOLE_BATCH,
    ) -> torch.Tensor:
        """Masked flow-matching loss of one action chunk per sample.

        Args:
            vl: Output of :meth:`encode`.
            state: ``(B, S)`` normalized state, ``S <= max_state_dim`` (zero-padded inside).
            actions: ``(B, H, A)`` normalized actions, ``H = action_horizon``, ``A <= max_action_dim``.
            action_is_pad: ``(B, H)`` bool, True past the episode end (excluded from the loss unless
                ``config.padded_steps_masked()`` is False, the official behaviour with ``pretrained``).
            embodiment_id: ``(B,)`` long projector slot in ``[0, 32)``.
            generator: Source of the noise and flow times (None: the global torch RNG).
            shard: This process's rows of the global batch (:class:`~framework.core.shard.BatchShard`):
                the noise and times are drawn, and the mask counted, over the global batch.

        Returns:
            Scalar ``sum(sq_err * mask) / mask.sum()`` over real action dims (and real steps, see above);
            under several processes this process's share, whose mean over processes is the global value.
        """
        horizon, max_action = self.config.action_horizon, self.config.max_action_dim
        if actions.ndim != 3 or actions.shape[1] != horizon or actions.shape[2] > max_action:
            raise ValueError(f"actions must be (B, H={horizon}, A<={max_action}), got {tuple(actions.shape)}")
        if action_is_pad.shape != actions.shape[:2]:
            raise ValueError(
                f"action_is_pad must be {tuple(actions.shape[:2])}, got {tuple(action_is_pad.shape)}"
            )
        self._frozen_to_eval()
        dims = actions.shape[2]
        padded = F.pad(actions.float(), (0, max_action - dims))
        dim_ok = torch.arange(max_action, device=actions.device) < dims
        step_ok = ~action_is_pad.to(torch.bool)
        if not self.config.padded_steps_masked():
            step_ok = torch.ones_like(step_ok)  # official: the action mask covers the whole horizon
        loss_mask = step_ok[..., None] & dim_ok
        return self.action_head.loss(
            vl.tokens,
            vl.mask,
            self._pad_state(state),
            padded,
            loss_mask.float(),
            embodiment_id.long(),
            generator,
            shard,
        )

    def sample_actions(
        self,
        vl: BackboneOutput,
        state: torch.Tensor,
        embodiment_id: torch.Tensor,
        action_dim: int,
        num_steps: int | None = None,
        generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Action chunk by Euler integration from ``N(0, I)``; ``vl`` is used as given (no VLM pass).

        Args:
            vl: Output of :meth:`encode`.
            state: ``(B, S)`` normalized state.
            embodiment_id: ``(B,)`` long.
            action_dim: Real action width ``A`` returned (``<= max_action_dim``).
            num_steps: Euler steps ``K`` (None: ``config.num_inference_steps``).
            generator: Source of the initial noise (None: the global torch RNG).
            noise: ``(B, H, max_action_dim)`` initial sample overriding ``generator`` (deterministic tests).

        Returns:
            ``(B, H, action_dim)`` float32 normalized actions.
        """
        if not 1 <= action_dim <= self.config.max_action_dim:
            raise ValueError(f"action_dim must be in [1, {self.config.max_action_dim}], got {action_dim}")
        steps = num_steps if num_steps is not None else self.config.num_inference_steps
        actions = self.action_head.sample(
            vl.tokens,
            vl.mask,
            self._pad_state(state),
            embodiment_id.long(),
            self.config.action_horizon,
            steps,
            noise=noise,
            generator=generator,
        )
        return actions[..., :action_dim]

    def predict_actions(
        self,
        images: torch.Tensor,
        instructions: list[str],
        state: torch.Tensor,
        embodiment_id: torch.Tensor,
        action_dim: int,
        hooks: HookInputs | None = None,
        image_mask: torch.Tensor | None = None,
        num_steps: int | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """:meth:`encode` once, then :meth:`sample_actions` (one VLM pass per chunk); see both for shapes."""
        vl = self.encode(images, instructions, hooks=hooks, image_mask=image_mask)
        return self.sample_actions(
            vl, state, embodiment_id, action_dim, num_steps=num_steps, generator=generator
        )

    @property
    def action_horizon(self) -> int:
        """``H``, actions per chunk."""
        return int(self.config.action_horizon)

    def vision_tower(self) -> nn.Module:
        """The SigLIP vision tower of the Eagle VLM (shared or deep-copied by per-frame demo encoders)."""
        return self.backbone.eagle_model.vision_model

    def num_parameters(self, trainable_only: bool = False) -> int:
        """Parameter count (all, or only those with ``requires_grad``)."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad or not trainable_only)
