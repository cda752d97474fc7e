"""Map the official UniSkill ISD state dict (``IDM`` of ``dynamics/idm.py``) onto our ISD's keys.

The official ``IDM`` (``snucmlrl/Viewpoint-Invariant-Latent-Action-Learning`` and ``KimHanjung/UniSkill``,
``dynamics/idm.py`` + ``dynamics/st_transformer.py``) names its modules differently from
:class:`backbones.uniskill.isd.InverseSkillDynamics`; the names and shapes below were derived from the
official module definitions (no code was copied). Every official tensor has a counterpart of the same shape:

- ``visual_encoder.*`` is torchvision's ``resnet18`` without avg-pool and fc (``0`` conv1, ``1`` bn1,
  ``4..7`` layer1..4 with ``conv1/bn1/conv2/bn2/downsample.{0,1}``); ours is a transformers ``ResNetModel``;
- ``transformer.layers.i.{norm1,norm2,norm3}``, ``{spatial,temporal}_attn.multihead_attn.*``,
  ``mlp.{fc1,fc2}`` -> ``blocks.i.*``;
- ``depth_proj.{1,2,3}``, ``modal_proj.{0,1,2}``, ``pos_embed_{spatial,temporal}``, ``proj``,
  ``skill_norm``, ``skill_proj``, ``latent_norm``, ``latent_proj`` -> our embeddings and heads.

The official ``IDM`` holds no depth model (it takes depth maps as input): our ``depth_model.*`` comes from
``ISDConfig.depth_pretrained``.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from backbones.uniskill.isd import InverseSkillDynamics

OFFICIAL_MARKERS = ("visual_encoder.", "depth_proj.", "modal_proj.", "transformer.layers.", "skill_proj.")

_FIXED = {  # our key -> official key
    "spatial_pos": "pos_embed_spatial",
    "temporal_pos": "pos_embed_temporal",
    "skill_head.0": "proj",
    "skill_head.1": "skill_norm",
    "skill_head.2": "skill_proj",
    "token_head.0": "latent_norm",
    "token_head.1": "latent_proj",
}
_BLOCK = {  # our block submodule -> official STBlock submodule
    "spatial_norm": "norm1",
    "temporal_norm": "norm2",
    "mlp_norm": "norm3",
    "spatial_attn": "spatial_attn.multihead_attn",
    "temporal_attn": "temporal_attn.multihead_attn",
    "mlp.0": "mlp.fc1",
    "mlp.2": "mlp.fc2",
}
_RESNET_STAGE = re.compile(r"rgb\.encoder\.stages\.(\d+)\.layers\.(\d+)\.(layer\.[01]|shortcut)\.(\w+)\.(.+)")
_CONV_BN = {  # our ResNet basic-layer part -> official (conv, batch norm)
    "layer.0": ("conv1", "bn1"),
    "layer.1": ("conv2", "bn2"),
    "shortcut": ("downsample.0", "downsample.1"),
}


def is_official_state_dict(state: dict[str, torch.Tensor]) -> bool:
    """True when the keys look like the official ``IDM`` layout (e.g. ``visual_encoder.0.weight``)."""
    return any(k.startswith(OFFICIAL_MARKERS) for k in state)


def official_key(ours: str) -> str | None:
    """The official key of one of our keys (None: no official counterpart, i.e. ``depth_model.*``).

    Raises:
        ValueError: An ``rgb.*`` key of a ResNet layout other than torchvision's basic-block ResNet.
    """
    if ours.startswith("depth_model."):
        return None
    module, _, leaf = ours.rpartition(".")
    if ours in _FIXED:
        return _FIXED[ours]
    if module in _FIXED:
        return f"{_FIXED[module]}.{leaf}"
    if ours.startswith("depth_embed."):
        i, rest = ours.removeprefix("depth_embed.").split(".", 1)
        return f"depth_proj.{int(i) + 1}.{rest}"  # official index 0 is the patch Rearrange
    if ours.startswith("fuse."):
        return "modal_proj." + ours.removeprefix("fuse.")
    if ours.startswith("blocks."):
        _, i, rest = ours.split(".", 2)
        for sub, off in _BLOCK.items():
            if rest.startswith(sub + "."):
                return f"transformer.layers.{i}.{off}.{rest.removeprefix(sub + '.')}"
    if ours.startswith("rgb.embedder.embedder."):
        rest = ours.removeprefix("rgb.embedder.embedder.")
        kind, tail = rest.split(".", 1)
        return f"visual_encoder.{0 if kind == 'convolution' else 1}.{tail}"
    match = _RESNET_STAGE.fullmatch(ours)
    if match:
        stage, layer, part, kind, tail = match.groups()
        conv, bn = _CONV_BN[part]
        name = {"convolution": conv, "normalization": bn}[kind]
        return f"visual_encoder.{int(stage) + 4}.{layer}.{name}.{tail}"
    raise ValueError(f"no official ISD counterpart known for {ours!r}")


def official_key_map(model: InverseSkillDynamics) -> dict[str, str]:
    """Official key -> our key for every tensor of ``model`` that the official ``IDM`` has.

    Args:
        model: Our ISD (its depth and block count decide the keys).

    Returns:
        The map; ``depth_model.*`` is not in it.
    """
    out = {}
    for ours in model.state_dict():
        off = official_key(ours)
        if off is not None:
            out[off] = ours
    return out


def convert_official_state_dict(
    state: dict[str, torch.Tensor], model: InverseSkillDynamics
) -> dict[str, torch.Tensor]:
    """Rename an official ``IDM`` state dict to our keys (no reshape is needed).

    Official keys with no counterpart keep their name, so the loader reports them as unexpected.

    Args:
        state: Official state dict (``module.`` prefixes already stripped).
        model: The target ISD.

    Returns:
        Our key -> tensor.
    """
    key_map = official_key_map(model)
    return {key_map.get(k, k): v for k, v in state.items()}


def to_official_state_dict(model: InverseSkillDynamics) -> dict[str, torch.Tensor]:
    """Our weights (depth model excluded) in the official ``IDM`` key layout; used by tests.

    Args:
        model: The source ISD.

    Returns:
        Official key -> tensor.
    """
    own = model.state_dict()
    return {off: own[ours].detach().clone() for off, ours in official_key_map(model).items()}
