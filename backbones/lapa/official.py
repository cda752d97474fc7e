"""Load the official LAPA LAQ checkpoint (``LatentActionPretraining/LAPA``, ``laq/laq_model/``) into our LAQ.

The official ``LatentActionQuantization`` state dict uses its own module names; this file maps them onto
:class:`backbones.lapa.laq.LatentActionQuantizer`. The key names and shapes were derived from the official
module definitions (``latent_action_quantization.py``, ``attention.py``, ``nsvq.py``); no code was copied.

Our blocks follow the official design, so every official tensor maps onto one of ours of the same shape
(no reshape), except two kinds that the official forward never uses and that we do not keep (reported as
``ignored``):

- ``layers.i.1.context_norm.{gamma,beta}``: the self-attention's context norm (self-attention has no context);
- ``layers.i.1.null_kv``: the self-attention's null key/values, an empty ``(heads, 0, dim_head)`` tensor
  (self-attention has no null keys); a non-empty one would be used, so it is reported as mis-shaped.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import torch

from backbones.lapa.config import LAQDims
from backbones.weights import LoadReport
from framework.core.errors import InvalidInputError

if TYPE_CHECKING:
    from backbones.lapa.laq import LatentActionQuantizer

OFFICIAL_MARKERS = ("to_patch_emb_first_frame.", "vq.codebooks", "enc_spatial_transformer.")
_TRANSFORMERS = {  # official transformer -> (ours, has cross-attention)
    "enc_spatial_transformer": ("enc_spatial", False),
    "enc_temporal_transformer": ("enc_temporal", False),
    "dec_spatial_transformer": ("dec_spatial", True),
}


def strip_module_prefix(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Drop the ``module.`` prefix DataParallel/accelerate put on keys (as the official ``load`` does)."""
    return {k.replace("module.", ""): v for k, v in state.items()}


def is_official_state_dict(state: dict[str, torch.Tensor]) -> bool:
    """True when the keys look like the official ``LatentActionQuantization`` layout."""
    return any(k.startswith(OFFICIAL_MARKERS) for k in strip_module_prefix(dict.fromkeys(state)))


def _depth(dims: LAQDims, name: str) -> int:
    return dims.temporal_depth if name == "enc_temporal_transformer" else dims.spatial_depth


def official_key_map(dims: LAQDims) -> dict[str, str]:
    """Official key -> our key, for every official tensor that has a counterpart (always of the same shape).

    Args:
        dims: Network dimensions.

    Returns:
        The map (official bias-free LayerNorms' ``gamma`` / zero ``beta`` buffer go to our ``weight`` /
        ``bias`` buffer).
    """
    m = {
        "to_patch_emb_first_frame.1.weight": "patch_embed.0.weight",
        "to_patch_emb_first_frame.1.bias": "patch_embed.0.bias",
        "to_patch_emb_first_frame.2.weight": "patch_embed.1.weight",
        "to_patch_emb_first_frame.2.bias": "patch_embed.1.bias",
        "to_patch_emb_first_frame.3.weight": "patch_embed.2.weight",
        "to_patch_emb_first_frame.3.bias": "patch_embed.2.bias",
        "spatial_rel_pos_bias.net.0.0.weight": "pos_bias.mlp.0.weight",
        "spatial_rel_pos_bias.net.0.0.bias": "pos_bias.mlp.0.bias",
        "spatial_rel_pos_bias.net.1.0.weight": "pos_bias.mlp.2.weight",
        "spatial_rel_pos_bias.net.1.0.bias": "pos_bias.mlp.2.bias",
        "spatial_rel_pos_bias.net.2.weight": "pos_bias.mlp.4.weight",
        "spatial_rel_pos_bias.net.2.bias": "pos_bias.mlp.4.bias",
        "to_pixels_first_frame.0.weight": "to_pixels.weight",
        "to_pixels_first_frame.0.bias": "to_pixels.bias",
        "vq.codebooks": "vq.codebook",
        "vq.project_in.weight": "vq.project_in.weight",
        "vq.project_in.bias": "vq.project_in.bias",
        "vq.project_out.weight": "vq.project_out.weight",
        "vq.project_out.bias": "vq.project_out.bias",
        "vq.cnn_encoder.0.weight": "vq.downsample.0.weight",
        "vq.cnn_encoder.0.bias": "vq.downsample.0.bias",
        "vq.cnn_encoder.2.weight": "vq.downsample.2.weight",
        "vq.cnn_encoder.2.bias": "vq.downsample.2.bias",
    }
    for off, (ours, cross) in _TRANSFORMERS.items():
        m[f"{off}.norm_out.gamma"] = f"{ours}.norm_out.weight"
        m[f"{off}.norm_out.beta"] = f"{ours}.norm_out.bias"
        for i in range(_depth(dims, off)):
            o, b = f"{off}.layers.{i}", f"{ours}.blocks.{i}"
            m[f"{o}.0.dsconv.weight"] = f"{b}.peg.conv.weight"
            m[f"{o}.0.dsconv.bias"] = f"{b}.peg.conv.bias"
            attns = [("1", "attn")] + ([("2", "cross")] if cross else [])
            for idx, name in attns:
                m[f"{o}.{idx}.norm.gamma"] = f"{b}.{name}.norm.weight"
                m[f"{o}.{idx}.norm.beta"] = f"{b}.{name}.norm.bias"
                for lin in ("to_q", "to_kv", "to_out"):
                    m[f"{o}.{idx}.{lin}.weight"] = f"{b}.{name}.{lin}.weight"
                m[f"{o}.{idx}.q_scale"] = f"{b}.{name}.q_scale"
                m[f"{o}.{idx}.k_scale"] = f"{b}.{name}.k_scale"
            if cross:
                m[f"{o}.2.context_norm.gamma"] = f"{b}.cross.norm_context.weight"
                m[f"{o}.2.context_norm.beta"] = f"{b}.cross.norm_context.bias"
                m[f"{o}.2.null_kv"] = f"{b}.cross.null_kv"
            m[f"{o}.3.0.weight"] = f"{b}.ff.norm.weight"  # the feed-forward's (biased) LayerNorm
            m[f"{o}.3.0.bias"] = f"{b}.ff.norm.bias"
            m[f"{o}.3.1.weight"] = f"{b}.ff.proj_in.weight"  # GEGLU: (value, gate) halves
            m[f"{o}.3.4.weight"] = f"{b}.ff.proj_out.weight"
    return m


def official_ignored_shapes(dims: LAQDims) -> dict[str, tuple[int, ...]]:
    """Official tensors the official forward never uses, with their shapes: skipped on load.

    The self-attention's ``context_norm`` (no context) and its empty ``null_kv`` (no null keys).

    Args:
        dims: Network dimensions.

    Returns:
        Official key -> official shape. A tensor of another shape is reported as mis-shaped.
    """
    out: dict[str, tuple[int, ...]] = {}
    for off in _TRANSFORMERS:
        for i in range(_depth(dims, off)):
            o = f"{off}.layers.{i}.1"
            out[f"{o}.context_norm.gamma"] = (dims.dim,)
            out[f"{o}.context_norm.beta"] = (dims.dim,)
            out[f"{o}.null_kv"] = (dims.heads, 0, dims.dim_head)
    return out


def convert_official_state_dict(
    state: dict[str, torch.Tensor], model: LatentActionQuantizer
) -> tuple[dict[str, torch.Tensor], LoadReport]:
    """Rename an official state dict to our keys (no reshape is needed for the mapped tensors).

    Args:
        state: Official ``LatentActionQuantization`` state dict (``module.`` prefixes allowed).
        model: The target network (its dims and shapes).

    Returns:
        ``(ours, report)``: our-key tensors of matching shape, and the report (``missing``: our keys not
        provided; ``unexpected``: official keys with no counterpart; ``ignored``: unused official tensors;
        ``mismatched``: mapped or ignored tensors of another shape, skipped). ``report.loaded`` is
        ``len(ours)``. A complete official checkpoint of the same dims gives a clean report (``ok``).
    """
    state = strip_module_prefix(state)
    key_map, ignored_keys = official_key_map(model.dims), official_ignored_shapes(model.dims)
    own = model.state_dict()
    ours: dict[str, torch.Tensor] = {}
    unexpected, ignored, mismatched = [], [], []
    for key, tensor in state.items():
        if key in ignored_keys:
            if tuple(tensor.shape) == ignored_keys[key]:
                ignored.append(key)
            else:
                mismatched.append(f"{key}: {tuple(tensor.shape)} vs {ignored_keys[key]} (unused)")
        elif key not in key_map:
            unexpected.append(key)
        elif tensor.shape != own[key_map[key]].shape:
            mismatched.append(f"{key}: {tuple(tensor.shape)} vs {tuple(own[key_map[key]].shape)}")
        else:
            ours[key_map[key]] = tensor
    missing = sorted(k for k in own if k not in ours)
    report = LoadReport(
        missing=missing,
        unexpected=sorted(unexpected),
        loaded=len(ours),
        ignored=sorted(ignored),
        mismatched=sorted(mismatched),
    )
    return ours, report


def read_official_file(path: str | Path) -> dict[str, torch.Tensor]:
    """Read an official checkpoint (``torch.save`` of the state dict; a safetensors file also works).

    Raises:
        InvalidInputError: Missing file, not a state dict, or not in the official layout.
    """
    path = Path(path)
    if not path.is_file():
        raise InvalidInputError(f"LAQ weights not found: {path}")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        state = load_file(str(path))
    else:
        state = torch.load(str(path), map_location="cpu", weights_only=True)
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not is_official_state_dict(state):
        raise InvalidInputError(f"{path} is not an official LAPA LAQ state dict")
    return state


def load_official_laq(model: LatentActionQuantizer, path: str | Path) -> LoadReport:
    """Copy the mapped tensors of an official checkpoint into ``model`` (the rest keep their values).

    Args:
        model: The target network.
        path: The official file.

    Returns:
        The load report (see :func:`convert_official_state_dict`).
    """
    ours, report = convert_official_state_dict(read_official_file(path), model)
    own = model.state_dict()
    with torch.no_grad():
        for key, tensor in ours.items():
            own[key].copy_(tensor)
    return report


def to_official_state_dict(model: LatentActionQuantizer, seed: int = 0) -> dict[str, torch.Tensor]:
    """Our weights in the official key layout (inverse map), plus the official-only unused tensors.

    Used to write synthetic official-layout checkpoints in tests.

    Args:
        model: The source network.
        seed: Seed of the unused self-attention context norms (random; the empty ``null_kv`` are empty).

    Returns:
        Official key -> tensor (LayerNorm ``beta`` buffers included, as the official state dict has them).
    """
    own = model.state_dict()
    out = {off: own[ours].detach().clone() for off, ours in official_key_map(model.dims).items()}
    gen = torch.Generator().manual_seed(seed)
    for key, shape in official_ignored_shapes(model.dims).items():
        out[key] = torch.randn(shape, generator=gen)
    return out
