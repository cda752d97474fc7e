"""``ISDConfig``: the UniSkill Inverse Skill Dynamics network (sizes, weights, freezing).

Import-light (no torch at module level): experiment files validate without loading a network.
:func:`backbones.uniskill.isd.build_isd` builds the module.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from framework.core.config import StrictModel

# Dimension presets. "full" is the official build (``train_uniskill.py``: num_layers=8, num_heads=4,
# hidden_dim=256, skill_dim=64, out_dim=768, idm_resolution=224) with a ResNet-18 RGB trunk and the
# Depth-Anything-V2-Small depth model. "tiny" keeps skill_dim=64 and the 16-pixel depth patches but
# shrinks everything else so that tests run in milliseconds.
ISD_PRESETS: dict[str, dict[str, Any]] = {
    "tiny": dict(
        num_layers=2,
        num_heads=2,
        hidden_dim=32,
        skill_dim=64,
        out_dim=48,
        idm_resolution=64,
        depth_resolution=56,
    ),
    "full": dict(
        num_layers=8,
        num_heads=4,
        hidden_dim=256,
        skill_dim=64,
        out_dim=768,
        idm_resolution=224,
        depth_resolution=518,
    ),
}


class ISDConfig(StrictModel):
    """The ISD network: preset, optional local weights and per-field overrides of the preset's dims.

    A dimension left at ``None`` takes the value of the ``size`` preset (:data:`ISD_PRESETS`);
    :meth:`resolved` returns all of them. ``idm_resolution`` must be a multiple of 32 (the RGB trunk's
    stride; its 2x-upsampled feature map must match the 16-pixel depth patch grid) and
    ``depth_resolution`` a multiple of 14 (the DINOv2 patch of the depth model).
    """

    size: Literal["tiny", "full"] = "full"  # dims preset and trunk sizes (tiny: random-init test model)
    pretrained: str | None = None  # local official ISD weights (.pt/.pth/.safetensors), e.g. idm.pth
    depth_pretrained: str | None = None  # local HF dir of depth-anything/Depth-Anything-V2-Small-hf
    rgb_pretrained: str | None = None  # local HF dir of an ImageNet ResNet-18 (microsoft/resnet-18)
    num_layers: int | None = Field(None, ge=1)  # spatio-temporal blocks (None: preset; full 8)
    num_heads: int | None = Field(None, ge=1)  # attention heads per block (None: preset; full 4)
    hidden_dim: int | None = Field(None, ge=1)  # transformer width (None: preset; full 256)
    skill_dim: int | None = Field(None, ge=1)  # skill vector size (None: preset; 64 in both presets)
    out_dim: int | None = Field(None, ge=1)  # FSD conditioning token width (None: preset; full 768)
    idm_resolution: int | None = Field(None, ge=32)  # square input side of RGB and depth (None: preset; 224)
    depth_resolution: int | None = Field(None, ge=14)  # depth model's input side (None: preset; 518)
    frozen: bool = True  # no gradients into the ISD and eval mode kept (the depth model is always frozen)

    def resolved(self) -> dict[str, int]:
        """The preset's dims with this config's non-``None`` overrides applied.

        Returns:
            ``num_layers, num_heads, hidden_dim, skill_dim, out_dim, idm_resolution, depth_resolution``.

        Raises:
            ValueError: When the dims are inconsistent (see the class docstring).
        """
        dims = dict(ISD_PRESETS[self.size])
        for key in dims:
            value = getattr(self, key)
            if value is not None:
                dims[key] = value
        if dims["hidden_dim"] % dims["num_heads"]:
            raise ValueError(
                f"hidden_dim {dims['hidden_dim']} is not divisible by num_heads {dims['num_heads']}"
            )
        if dims["idm_resolution"] % 32:
            raise ValueError(f"idm_resolution {dims['idm_resolution']} is not a multiple of 32")
        if dims["depth_resolution"] % 14:
            raise ValueError(f"depth_resolution {dims['depth_resolution']} is not a multiple of 14")
        return dims
