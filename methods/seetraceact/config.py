"""Config of SeeTraceAct; its ablations (the paper's Table 4) are fields of this one config."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, Literal

from pydantic import Field, model_validator

from framework.core import METHODS, MethodConfig

if TYPE_CHECKING:
    from backbones.gr00t_n15.model import Gr00tN15
    from methods.seetraceact.method import SeeTraceActMethod


@METHODS.register("seetraceact")
class SeeTraceActConfig(MethodConfig):
    """SeeTraceAct: V-JEPA 2 video tokens, query tokens as a latent plan, visibility-aware trace decoder.

    Defaults are the paper's (App. B, Table 5). Table 4 ablations: ``trace: none`` (w/o trace
    supervision), ``validity_head: false`` (w/o validity head), ``video_encoder: siglip`` (w/o
    action-aware video encoder), ``trace: 3d`` (w/ 3D trace supervision); the no-demonstration row is the
    ``no_demo`` method.
    """

    tiny_overrides: ClassVar[dict[str, Any]] = {
        "encoder_size": "tiny",
        "num_frames": 4,
        "perceiver_heads": 2,
        "perceiver_head_dim": 16,
    }

    # --- demo video (hook 1) ---
    video_encoder: Literal["vjepa2", "siglip"] = "vjepa2"  # ablation: siglip = w/o action-aware encoder
    encoder_size: Literal["tiny", "small", "vitl"] = "vitl"  # V-JEPA 2 preset (vitl = ViT-L fpc64-256)
    encoder_pretrained: str | None = None  # local V-JEPA 2 checkpoint dir (HF layout); None: random init
    num_frames: int = Field(64, ge=2)  # demo frames sampled uniformly over the episode
    encoder_image_size: int | None = Field(None, ge=16)  # None: the encoder's own (256 V-JEPA 2, 224 SigLIP)
    num_video_tokens: int = Field(32, ge=1)  # Perceiver Resampler latents = video tokens
    perceiver_depth: int = Field(2, ge=1)  # resampler cross-attention blocks
    perceiver_heads: int = Field(8, ge=1)  # resampler attention heads
    perceiver_head_dim: int = Field(64, ge=8)  # resampler head width
    # --- latent plan (hook 2) and trace supervision (hook 3) ---
    num_trace_points: int = Field(5, ge=1)  # N: query tokens, one per future trace point
    trace_stride: int = Field(5, ge=1)  # Delta: frames between trace points (targets at t + n*Delta)
    trace: Literal["2d", "3d", "none"] = "2d"  # ablations: 3d = world-frame eef points, none = no L_trace
    validity_head: bool = True  # ablation: False drops the validity head and L_valid (see the next field)
    # w/o validity head: regress the points in front of the camera, targets unclipped (in_front, the
    # paper's reading), or every point with its target clipped to [0, 1] (clipped)
    no_validity_targets: Literal["in_front", "clipped"] = "in_front"
    trace_cameras: list[str] = Field(default_factory=lambda: ["front", "side"], min_length=1)  # static views
    decoder_hidden: int | None = Field(None, ge=1)  # trace-head MLP width (None: the VLM width)
    lambda_trace: float = Field(0.2, ge=0)  # weight of L_trace in L_total
    lambda_valid: float = Field(1.0, ge=0)  # weight of L_valid in L_trace

    @model_validator(mode="after")
    def _check(self) -> SeeTraceActConfig:
        if self.video_encoder == "siglip" and self.encoder_pretrained is not None:
            raise ValueError(
                "encoder_pretrained applies to video_encoder 'vjepa2' (SigLIP is the backbone's)"
            )
        if len(set(self.trace_cameras)) != len(self.trace_cameras):
            raise ValueError(f"trace_cameras has duplicates: {self.trace_cameras}")
        return self

    @property
    def trace_offsets(self) -> tuple[int, ...]:
        """Frame offsets of the trace targets: ``(Delta, 2 Delta, ..., N Delta)``."""
        return tuple(self.trace_stride * n for n in range(1, self.num_trace_points + 1))

    def random_frozen_encoders(self) -> list[str]:
        """``encoder_pretrained`` when a V-JEPA 2 ViT-L is built without weights (SigLIP: the backbone's)."""
        random = (
            self.video_encoder == "vjepa2" and self.encoder_size == "vitl" and not self.encoder_pretrained
        )
        return ["encoder_pretrained (V-JEPA 2 ViT-L)"] if random else []

    def build(self, backbone: Gr00tN15) -> SeeTraceActMethod:
        """Create the method (demo encoder, resampler, query tokens, trace decoder)."""
        from methods.seetraceact.method import SeeTraceActMethod

        return SeeTraceActMethod(self, backbone)
