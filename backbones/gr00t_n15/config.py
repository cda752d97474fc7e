"""The ``gr00t_n15`` backbone config (experiment-file section ``backbone:``).

Importing this module registers the config; it imports no heavy library. :meth:`Gr00tN15Config.build`
constructs the network (``backbones.gr00t_n15.model``).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Literal

from pydantic import Field

from framework.core.config import RegisteredConfig
from framework.core.registry import BACKBONES

if TYPE_CHECKING:
    from backbones.gr00t_n15.model import Gr00tN15

log = logging.getLogger(__name__)


@BACKBONES.register("gr00t_n15")
class Gr00tN15Config(RegisteredConfig):
    """GR00T N1.5: Eagle VLM (SigLIP + truncated Qwen3) and the flow-matching action expert.

    Defaults are the official fine-tuning defaults (``tune_llm`` off, everything else on). With random
    init (no ``pretrained``) a frozen LLM stays random: experiment files choose the flags.
    """

    size: Literal["tiny", "small", "n1.5"] = "small"  # dimension preset (backbones/gr00t_n15/dims.py)
    pretrained: str | None = None  # local dir of nvidia/GR00T-N1.5-3B (config.json + safetensors)
    tokenizer: str | None = None  # local HF tokenizer dir (needed with real weights); None: offline bytes
    tune_llm: bool = False  # train the Qwen3 layers and token embeddings
    tune_visual: bool = True  # train the SigLIP tower and the mlp1 connector
    tune_projector: bool = True  # train state encoder, action encoder/decoder, action position embedding
    tune_diffusion_model: bool = True  # train the DiT
    action_horizon: int = Field(16, ge=1)  # action chunk length H
    num_inference_steps: int = Field(4, ge=1)  # Euler steps K of sample_actions
    max_state_dim: int = Field(64, ge=1)  # state is zero-padded to this width
    max_action_dim: int = Field(32, ge=1)  # actions are zero-padded to this width
    # mask padded VL tokens in the DiT cross-attention and the VL self-attention; the official N1.5 does
    # not (its quirk); set False for weight parity
    mask_vl_padding: bool = True
    select_layer: int | None = Field(None, ge=1)  # LLM layers kept (None: the preset's; n1.5 uses 12)
    dropout: float | None = Field(None, ge=0.0, lt=1.0)  # DiT / VL self-attn dropout (None: preset's)
    mlp_connector_layers: Literal[1, 2] | None = None  # mlp1 form (None: preset's; n1.5 uses 1)
    use_pixel_shuffle: bool | None = None  # 2x2 space-to-depth before mlp1 (None: preset's; n1.5: off)
    attn_implementation: Literal["sdpa", "eager"] = "sdpa"  # transformers attention of SigLIP and Qwen3
    strict_load: bool = False  # with `pretrained`: fail on missing / unexpected / mis-shaped keys

    def build(self) -> Gr00tN15:
        """Build the model, apply the freezing flags and load ``pretrained`` if set.

        Returns:
            The model (fp32, train mode, on the current default device).
        """
        from backbones.gr00t_n15.model import Gr00tN15

        model = Gr00tN15(self)
        if self.pretrained is not None:
            from backbones.gr00t_n15.pretrained import load_official_weights

            if self.tokenizer is None:
                log.warning(
                    "backbone.pretrained is set but backbone.tokenizer is not: the offline byte tokenizer's "
                    "ids do not match the checkpoint's embedding rows; point backbone.tokenizer at the "
                    "Eagle tokenizer directory"
                )
            report = load_official_weights(model, self.pretrained, strict=self.strict_load)
            log.info("loaded %s: %s", self.pretrained, report)
        return model
