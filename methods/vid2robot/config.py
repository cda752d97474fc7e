"""Config of the Vid2Robot baseline (the paper's App. B re-implementation on the shared backbone)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar

from pydantic import Field

from framework.core import METHODS, MethodConfig

if TYPE_CHECKING:
    from backbones.gr00t_n15.model import Gr00tN15
    from framework.config.schema import DataConfig
    from methods.vid2robot.method import Vid2RobotMethod


@METHODS.register("vid2robot")
class Vid2RobotConfig(MethodConfig):
    """Vid2Robot: SigLIP demo tokens via a Perceiver Resampler, plus VVCL and VTCL sigmoid contrastive losses.

    Defaults follow the paper (App. B): 64 demo frames at 224x224 through the backbone's SigLIP (frozen
    copy), 32 video tokens; ``L = L_act + lambda_vvcl L_VVCL + lambda_vtcl L_VTCL``. VVCL is dropped in the
    same-embodiment setting (the demo is the robot's own video: VVCL is already at its minimum): ``vvcl``
    left unset resolves to ``not data.same_embodiment_demos``. ``text_encoder`` names a local SigLIP
    checkpoint at full scale; None is a tiny random tower.
    """

    tiny_overrides: ClassVar[dict[str, Any]] = {
        "num_frames": 4,
        "perceiver_heads": 2,
        "perceiver_head_dim": 16,
        "pool_heads": 2,
        "embed_dim": 16,
    }

    # --- demo video (hook 1) ---
    num_frames: int = Field(64, ge=1)  # demo (and robot-video) frames sampled uniformly over the episode
    encoder_image_size: int | None = Field(None, ge=14)  # SigLIP input side; None: the backbone's (224)
    num_video_tokens: int = Field(32, ge=1)  # Perceiver Resampler latents = video tokens
    perceiver_depth: int = Field(2, ge=1)  # resampler cross-attention blocks
    perceiver_heads: int = Field(8, ge=1)  # resampler attention heads
    perceiver_head_dim: int = Field(64, ge=8)  # resampler head width
    # --- contrastive losses (hook 3, training only) ---
    vvcl: bool | None = None  # prompt-robot video contrastive loss (None: off for same-embodiment demos)
    robot_camera: str | None = None  # camera of the robot's own video for VVCL (None: first of data.cameras)
    pool_heads: int = Field(8, ge=1)  # heads of the one-query attention pools (must divide the VLM width)
    embed_dim: int = Field(512, ge=1)  # shared width of the projected video / text embeddings
    text_encoder: str | None = None  # local SigLIP checkpoint dir (SiglipModel / SiglipTextModel); None: tiny
    text_tokenizer: str | None = None  # local tokenizer dir (None: text_encoder's; tiny: byte-level offline)
    text_max_length: int = Field(64, ge=1)  # tokens per instruction (SigLIP pads to 64)
    init_temperature: float = Field(10.0, gt=0)  # tau = exp(t'), t' initialized to log(init_temperature)
    init_bias: float = -10.0  # b, the learnable logit bias, initial value (SigLIP: -10)
    lambda_vvcl: float = Field(1.0, ge=0)  # weight of L_VVCL in L_total
    lambda_vtcl: float = Field(1.0, ge=0)  # weight of L_VTCL in L_total

    def resolve_for(self, data: DataConfig) -> Vid2RobotConfig:
        """Fill ``vvcl`` from the demo setting when unset (the paper's App. B)."""
        if self.vvcl is not None:
            return self
        return self.model_copy(update={"vvcl": not data.same_embodiment_demos})

    @property
    def init_logit_scale(self) -> float:
        """``t'`` at initialization: ``log(init_temperature)``."""
        return math.log(self.init_temperature)

    def build(self, backbone: Gr00tN15) -> Vid2RobotMethod:
        """Create the method (demo encoder, resampler, attention pools, projections, text encoder)."""
        from methods.vid2robot.method import Vid2RobotMethod

        return Vid2RobotMethod(self, backbone)
