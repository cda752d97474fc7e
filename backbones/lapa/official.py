"""Load the official LAPA LAQ checkpoint (``LatentActionPretraining/LAPA``, ``laq/laq_model/``) into our LAQ.

The official ``LatentActionQuantization`` state dict uses its own module names; this file maps them onto
:class:`backbones.lapa.laq.LatentActionQuantizer`. The key names and shapes were derived from the official
module definitions (``latent_action_quantization.py``, ``attention.py``, ``nsvq.py``); no code was copied.

Our blocks differ from the official ones in a few places (``backbones/lapa/README.md``, "Official
checkpoint"), so some official tensors have no counterpart and some of ours stay at their current values:

- official attention has null key/values and learned q/k scales (cosine-sim attention): ``null_kv``,
  ``q_scale``, ``k_scale`` are unmapped;
- the official feed-forward is a bias-free GEGLU (``ff.1``: ``dim -> 2 * int(8 * dim / 3)``, ``ff.4``):
  unmapped; our GELU MLP's two Linears stay unfilled;
- the official continuous position bias is ``dim`` wide with LeakyReLU; ours is ``dim // 4`` wide with SiLU:
  unmapped / unfilled;
- the self-attention ``context_norm`` is unused by the official forward (no context): ignored.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import torch

from backbones.lapa.config import LAQDims
from backbones.weights import LoadReport
from framework.errors import InvalidInputError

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
    """Official key -> our key, for every official tensor that has a counterpart of the same shape.

    Args:
        dims: Network dimensions.

    Returns:
        The map (official LayerNorms' ``gamma`` / ``beta`` go to our ``weight`` / ``bias``).
    """
    m = {
        "to_patch_emb_first_frame.1.weight": "patch_embed.0.weight",
        "to_patch_emb_first_frame.1.bias": "patch_embed.0.bias",
        "to_patch_emb_first_frame.2.weight": "patch_embed.1.weight",
        "to_patch_emb_first_frame.2.bias": "patch_embed.1.bias",
        "to_patch_emb_first_frame.3.weight": "patch_embed.2.weight",
        "to_patch_emb_first_frame.3.bias": "patch_embed.2.bias",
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
            if cross:
                m[f"{o}.2.context_norm.gamma"] = f"{b}.cross.norm_context.weight"
                m[f"{o}.2.context_norm.beta"] = f"{b}.cross.norm_context.bias"
            m[f"{o}.3.0.weight"] = f"{b}.mlp.0.weight"  # the feed-forward's LayerNorm
            m[f"{o}.3.0.bias"] = f"{b}.mlp.0.bias"
    return m


def official_unmapped_shapes(dims: LAQDims) -> dict[str, tuple[int, ...]]:
    """Official tensors with no counterpart in our LAQ, with their official shapes.

    Args:
        dims: Network dimensions.

    Returns:
        Official key -> shape (null key/values, q/k scales, GEGLU feed-forward, position-bias MLP).
    """
    d, h, dh = dims.dim, dims.heads, dims.dim_head
    inner = int(dims.mlp_ratio * (2 / 3) * d)
    out: dict[str, tuple[int, ...]] = {
        "spatial_rel_pos_bias.net.0.0.weight": (d, 2),
        "spatial_rel_pos_bias.net.0.0.bias": (d,),
        "spatial_rel_pos_bias.net.1.0.weight": (d, d),
        "spatial_rel_pos_bias.net.1.0.bias": (d,),
        "spatial_rel_pos_bias.net.2.weight": (h, d),
        "spatial_rel_pos_bias.net.2.bias": (h,),
    }
    for off, (_, cross) in _TRANSFORMERS.items():
        for i in range(_depth(dims, off)):
            o = f"{off}.layers.{i}"
            for idx, null in [("1", 0)] + ([("2", 2)] if cross else []):
                out[f"{o}.{idx}.null_kv"] = (h, 2 * null, dh)
                out[f"{o}.{idx}.q_scale"] = (dh,)
                out[f"{o}.{idx}.k_scale"] = (dh,)
            out[f"{o}.3.1.weight"] = (2 * inner, d)
            out[f"{o}.3.4.weight"] = (d, inner)
    return out


def official_ignored_shapes(dims: LAQDims) -> dict[str, tuple[int, ...]]:
    """Official tensors the official forward never uses (self-attention ``context_norm``): skipped."""
    out: dict[str, tuple[int, ...]] = {}
    for off in _TRANSFORMERS:
        for i in range(_depth(dims, off)):
            out[f"{off}.layers.{i}.1.context_norm.gamma"] = (dims.dim,)
            out[f"{off}.layers.{i}.1.context_norm.beta"] = (dims.dim,)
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
        ``mismatched``: mapped tensors of another shape, skipped). ``report.loaded`` is ``len(ours)``.
    """
    state = strip_module_prefix(state)
    key_map, ignored_keys = official_key_map(model.dims), official_ignored_shapes(model.dims)
    own = model.state_dict()
    ours: dict[str, torch.Tensor] = {}
    unexpected, ignored, mismatched = [], [], []
    for key, tensor in state.items():
        if key in ignored_keys:
            ignored.append(key)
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
    """Our weights in the official key layout (inverse map), with random official-only tensors.

    Used to write synthetic official-layout checkpoints in tests.

    Args:
        model: The source network.
        seed: Seed of the official-only tensors (unmapped and ignored keys).

    Returns:
        Official key -> tensor (LayerNorm ``beta`` buffers included, as the official state dict has them).
    """
    own = model.state_dict()
    out = {off: own[ours].detach().clone() for off, ours in official_key_map(model.dims).items()}
    gen = torch.Generator().manual_seed(seed)
    extra = {**official_unmapped_shapes(model.dims), **official_ignored_shapes(model.dims)}
    for key, shape in extra.items():
        out[key] = torch.randn(shape, generator=gen)
    return out
