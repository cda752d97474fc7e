"""Config of the ViVLA baseline (paper App. B): SeeTraceAct's video tokens plus LAQ-supervised LACT tokens."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, Literal

from pydantic import Field, model_validator

from framework.core import METHODS, MethodConfig

if TYPE_CHECKING:
    from backbones.gr00t_n15.model import Gr00tN15
    from methods.vivla.method import ViVLAMethod


@METHODS.register("vivla")
class ViVLAConfig(MethodConfig):
    """ViVLA: V-JEPA 2 video tokens, 9 LACT query tokens predicting frozen-LAQ latent actions.

    Defaults follow the paper (App. B) where it is explicit (V-JEPA 2 + Perceiver Resampler, 32 video
    tokens, 64 frames, 8 demo-segment tokens + 1 robot token, LAPA's LAQ with 4 codes of 8) and
    ``shared/reference/methods.md`` ("Choices for the ViVLA plugin", [G]) elsewhere: ``lambda_lact`` 1.0.
    ``lact_loss: regression`` swaps the code CE for an MSE [G] from a ``Linear(D -> L * quant_dim)`` head
    to the LAQ's pre-quantization latents (``latent_delta``).
    """

    tiny_overrides: ClassVar[dict[str, Any]] = {
        "encoder_size": "tiny",
        "num_frames": 16,
        "perceiver_heads": 2,
        "perceiver_head_dim": 16,
        "laq_size": "tiny",
    }

    # --- demo video (hook 1), exactly as SeeTraceAct ---
    video_encoder: Literal["vjepa2"] = "vjepa2"  # fixed: ViVLA shares SeeTraceAct's action-aware encoder
    encoder_size: Literal["tiny", "small", "vitl"] = "vitl"  # V-JEPA 2 preset (vitl = ViT-L fpc64-256)
    encoder_pretrained: str | None = None  # local V-JEPA 2 checkpoint dir (HF layout); None: random init
    num_frames: int = Field(64, ge=9)  # demo frames sampled uniformly (>= num_demo_segments + 1)
    encoder_image_size: int | None = Field(None, ge=16)  # None: the encoder's own (256 for V-JEPA 2)
    num_video_tokens: int = Field(32, ge=1)  # Perceiver Resampler latents = video tokens
    perceiver_depth: int = Field(2, ge=1)  # resampler cross-attention blocks
    perceiver_heads: int = Field(8, ge=1)  # resampler attention heads
    perceiver_head_dim: int = Field(64, ge=8)  # resampler head width
    # --- LACT query tokens (hook 2) and their latent-action labels (hook 3) ---
    num_demo_segments: int = Field(8, ge=1)  # demo segments = demo LACT tokens (+1 robot token: 9 in all)
    laq_size: Literal["tiny", "full"] = "full"  # frozen LAQ preset (full = the official LAPA LAQ dims)
    laq_pretrained: str | None = None  # LatentActionQuantizer.save safetensors; None: random init (tests)
    lact_camera: str = "observation.images.front"  # robot camera of the robot label LAQ(o_t, o_{t+H})
    lambda_lact: float = Field(1.0, ge=0)  # weight of loss/lact_demo and loss/lact_robot in L_total [G]
    lact_loss: Literal["ce", "regression"] = "ce"  # CE on the LAQ codes, or MSE to its continuous latents [G]

    @model_validator(mode="after")
    def _check(self) -> ViVLAConfig:
        if self.num_frames < self.num_demo_segments + 1:
            raise ValueError(
                f"num_frames {self.num_frames} must be >= num_demo_segments + 1 "
                f"= {self.num_demo_segments + 1}"
            )
        return self

    def segment_boundaries(self) -> tuple[int, ...]:
        """Indices, into the ``num_frames`` sampled demo frames, of the ``S + 1`` segment boundaries.

        ``b_i = floor(i * (T - 1) / S)`` for ``i = 0..S``: segment ``s`` is the frame pair
        ``(b_s, b_{s+1})`` (consecutive segments share a boundary frame; the first and the last sampled
        frames are ``b_0 = 0`` and ``b_S = T - 1``). T = 64, S = 8: 0, 7, 15, 23, 31, 39, 47, 55, 63.
        """
        t, s = self.num_frames, self.num_demo_segments
        return tuple(i * (t - 1) // s for i in range(s + 1))

    def random_frozen_encoders(self) -> list[str]:
        """The V-JEPA 2 ViT-L (``encoder_pretrained``) and full LAQ (``laq_pretrained``) without weights."""
        out = []
        if self.encoder_size == "vitl" and not self.encoder_pretrained:
            out.append("encoder_pretrained (V-JEPA 2 ViT-L)")
        if self.laq_size == "full" and not self.laq_pretrained:
            out.append("laq_pretrained (LAPA LAQ, full)")
        return out

    def build(self, backbone: Gr00tN15) -> ViVLAMethod:
        """Create the method (demo encoder + frozen LAQ, resampler, LACT queries, LACT head)."""
        from methods.vivla.method import ViVLAMethod

        return ViVLAMethod(self, backbone)
