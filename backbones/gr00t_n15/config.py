"""The ``gr00t_n15`` backbone config (experiment-file section ``backbone:``).

Importing this module registers the config; it imports no heavy library. :meth:`Gr00tN15Config.build`
constructs the network (``backbones.gr00t_n15.model``).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Literal

from pydantic import Field, model_validator

from framework.core.config import RegisteredConfig
from framework.core.registry import BACKBONES

if TYPE_CHECKING:
    from backbones.gr00t_n15.model import Gr00tN15

log = logging.getLogger(__name__)


@BACKBONES.register("gr00t_n15")
class Gr00tN15Config(RegisteredConfig):
    """GR00T N1.5: Eagle VLM (SigLIP + truncated Qwen3) and the flow-matching action expert.

    The freezing defaults are those of NVIDIA's ``GR00T_N1_5.from_pretrained`` (``tune_llm`` off, everything
    else on). Official N1.5 fine-tuning (NVIDIA ``scripts/gr00t_finetune.py``, lerobot's ``GrootConfig``)
    also freezes the vision tower (``tune_visual`` false); the paper-scale experiment files set that. With
    random init (no ``pretrained``) a frozen part stays random: experiment files choose the flags.

    The three ``None``-able switches resolve by ``pretrained``: with weights they take the official
    behaviour (no VL padding mask, padded horizon steps in the loss, strict load for the ``n1.5``
    preset), without weights our defaults (both masks on, non-strict load); see :meth:`vl_padding_masked`,
    :meth:`padded_steps_masked` and :meth:`load_is_strict`.
    """

    # dimension preset (backbones/gr00t_n15/dims.py)
    size: Literal["tiny", "small", "medium", "n1.5"] = "small"
    # local dir or Hugging Face id (nvidia/GR00T-N1.5-3B, resolved in the HF cache) of the checkpoint
    pretrained: str | None = None
    # local HF tokenizer dir or Hub id (required with n1.5 `pretrained`); None: offline byte tokenizer
    tokenizer: str | None = None
    tune_llm: bool = False  # train the Qwen3 layers and token embeddings
    tune_visual: bool = True  # train the SigLIP tower and the mlp1 connector
    tune_projector: bool = True  # train state encoder, action encoder/decoder, action position embedding
    tune_diffusion_model: bool = True  # train the DiT
    action_horizon: int = Field(16, ge=1)  # action chunk length H
    num_inference_steps: int = Field(4, ge=1)  # Euler steps K of sample_actions
    max_state_dim: int = Field(64, ge=1)  # state is zero-padded to this width
    max_action_dim: int = Field(32, ge=1)  # actions are zero-padded to this width
    # mask padded VL tokens in the DiT cross-attention and the VL self-attention; the official N1.5 does
    # not (its quirk). None: official (False) with `pretrained`, True without
    mask_vl_padding: bool | None = None
    # leave action steps past the episode end (they repeat the last action) out of the loss; the official
    # N1.5 keeps them (its action_mask covers the whole horizon). None: official (False) with `pretrained`
    mask_padded_steps: bool | None = None
    select_layer: int | None = Field(None, ge=1)  # LLM layers kept (None: the preset's; n1.5 uses 12)
    dropout: float | None = Field(None, ge=0.0, lt=1.0)  # DiT / VL self-attn dropout (None: preset's)
    mlp_connector_layers: Literal[1, 2] | None = None  # mlp1 form (None: preset's; n1.5 uses 1)
    use_pixel_shuffle: bool | None = None  # 2x2 space-to-depth before mlp1 (None: preset's; n1.5: off)
    attn_implementation: Literal["sdpa", "eager"] = "sdpa"  # transformers attention of SigLIP and Qwen3
    # with `pretrained`: fail on missing / unexpected / mis-shaped keys (None: strict for the n1.5 preset)
    strict_load: bool | None = None

    @model_validator(mode="after")
    def _official_weights_need_their_tokenizer(self) -> Gr00tN15Config:
        if self.size == "n1.5" and self.pretrained is not None and self.tokenizer is None:
            raise ValueError(
                "backbone.pretrained is set but backbone.tokenizer is not: the offline byte tokenizer's ids "
                "do not match the checkpoint's embedding rows; set backbone.tokenizer to the Eagle tokenizer "
                "(a local copy or the Hub id lerobot/eagle2hg-processor-groot-n1p5)"
            )
        return self

    def vl_padding_masked(self) -> bool:
        """``mask_vl_padding`` resolved: False (official) with ``pretrained``, True without."""
        return self.mask_vl_padding if self.mask_vl_padding is not None else self.pretrained is None

    def padded_steps_masked(self) -> bool:
        """``mask_padded_steps`` resolved: False (official) with ``pretrained``, True without."""
        return self.mask_padded_steps if self.mask_padded_steps is not None else self.pretrained is None

    def load_is_strict(self) -> bool:
        """``strict_load`` resolved: True for the ``n1.5`` preset (official weights), False otherwise."""
        return self.strict_load if self.strict_load is not None else self.size == "n1.5"

    def build(self) -> Gr00tN15:
        """Build the model, apply the freezing flags and load ``pretrained`` if set.

        Returns:
            The model (fp32, train mode, on the current default device).
        """
        from backbones.gr00t_n15.model import Gr00tN15

        model = Gr00tN15(self)
        if self.pretrained is not None:
            from backbones.gr00t_n15.pretrained import load_official_weights
            from backbones.hub import resolve_pretrained

            directory = resolve_pretrained(self.pretrained, "backbone.pretrained")
            report = load_official_weights(model, directory, strict=self.load_is_strict())
            log.info("loaded %s: %s", self.pretrained, report)
        return model
