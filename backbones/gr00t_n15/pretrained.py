"""Official GR00T N1.5 checkpoints: load a local ``nvidia/GR00T-N1.5-3B`` copy, write the same layout.

A checkpoint directory holds ``config.json`` (``model_type: gr00t_n1_5`` with ``backbone_cfg`` and
``action_head_cfg``) and either sharded ``model-0000X-of-0000N.safetensors`` plus
``model.safetensors.index.json`` or a single ``model.safetensors``. Our module names equal the official
ones, so keys map by identity; keys GR00T never uses (the LLM's ``lm_head``, LLM layers at or beyond
``select_layer``, the SigLIP pooling head) are skipped and reported as *ignored*.

Qwen3-1.7B ties its input embeddings to ``lm_head``. A checkpoint saved by lerobot (safetensors drops one
tensor of a tied pair) keeps only ``language_model.lm_head.weight``; when ``embed_tokens`` is absent,
``lm_head`` fills it.
"""

from __future__ import annotations

import json
import logging
import re
from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from backbones.weights import LoadReport
from framework.core.errors import DatasetError, InvalidInputError

if TYPE_CHECKING:
    from backbones.gr00t_n15.model import Gr00tN15

log = logging.getLogger(__name__)

CONFIG_FILE = "config.json"
INDEX_FILE = "model.safetensors.index.json"
SINGLE_FILE = "model.safetensors"
EAGLE_PATH = "NVEagle/eagle_er-qwen3_1_7B-Siglip2_400M_stage1_5_128gpu_er_v7_1mlp_nops"
KEY_PREFIXES_STRIPPED = ("_groot_model.",)  # LeRobot's GrootPolicy wrapper prefix
EMBED_KEY = "backbone.eagle_model.language_model.model.embed_tokens.weight"
LM_HEAD_KEY = "backbone.eagle_model.language_model.lm_head.weight"  # tied to EMBED_KEY in Qwen3-1.7B


def official_config(model: Gr00tN15) -> dict[str, Any]:
    """``config.json`` of ``model`` in the official ``gr00t_n1_5`` schema.

    A ``dcvla_dims`` entry (not part of the official schema, ignored by it) records our resolved
    dimensions so that the loader can also check the VLM sizes of checkpoints we wrote.
    """
    dims, cfg = model.dims, model.config
    dit = {
        "attention_head_dim": dims.dit_head_dim,
        "cross_attention_dim": dims.llm_hidden,
        "dropout": dims.dropout,
        "final_dropout": True,
        "interleave_self_attention": True,
        "norm_type": "ada_norm",
        "num_attention_heads": dims.dit_heads,
        "num_layers": dims.dit_layers,
        "output_dim": dims.action_hidden_size,
        "positional_embeddings": None,
    }
    vl_self_attention = {
        "attention_head_dim": dims.vl_head_dim,
        "dropout": dims.dropout,
        "final_dropout": True,
        "num_attention_heads": dims.vl_heads,
        "num_layers": dims.vl_layers,
        "positional_embeddings": None,
    }
    action_head = {
        "action_dim": cfg.max_action_dim,
        "action_horizon": cfg.action_horizon,
        "add_pos_embed": True,
        "backbone_embedding_dim": dims.llm_hidden,
        "diffusion_model_cfg": dit,
        "hidden_size": dims.action_hidden_size,
        "input_embedding_dim": dims.input_embedding_dim,
        "max_action_dim": cfg.max_action_dim,
        "max_num_embodiments": dims.max_num_embodiments,
        "max_seq_len": dims.max_seq_len,
        "max_state_dim": cfg.max_state_dim,
        "model_dtype": "float32",
        "noise_beta_alpha": 1.5,
        "noise_beta_beta": 1.0,
        "noise_s": 0.999,
        "num_inference_timesteps": cfg.num_inference_steps,
        "num_target_vision_tokens": dims.num_future_tokens,
        "num_timestep_buckets": 1000,
        "tune_diffusion_model": cfg.tune_diffusion_model,
        "tune_projector": cfg.tune_projector,
        "use_vlln": True,
        "vl_self_attention_cfg": vl_self_attention,
    }
    backbone = {
        "eagle_path": EAGLE_PATH,
        "load_bf16": False,
        "project_to_dim": None,
        "reproject_vision": False,
        "select_layer": dims.llm_layers,
        "tune_llm": cfg.tune_llm,
        "tune_visual": cfg.tune_visual,
        "use_flash_attention": True,
    }
    return {
        "action_dim": cfg.max_action_dim,
        "action_head_cfg": action_head,
        "action_horizon": cfg.action_horizon,
        "architectures": ["GR00T_N1_5"],
        "attn_implementation": None,
        "backbone_cfg": backbone,
        "compute_dtype": "float32",
        "hidden_size": dims.llm_hidden,
        "model_dtype": "float32",
        "model_type": "gr00t_n1_5",
        "torch_dtype": "float32",
        "dcvla_dims": {**dims.__dict__, "size": cfg.size},
    }


def _expected_fields(model: Gr00tN15) -> dict[str, Any]:
    """Dotted config.json fields that fix parameter shapes, with the model's values."""
    dims, cfg = model.dims, model.config
    fields: dict[str, Any] = {
        "backbone_cfg.select_layer": dims.llm_layers,
        "backbone_cfg.project_to_dim": None,
        "action_head_cfg.input_embedding_dim": dims.input_embedding_dim,
        "action_head_cfg.backbone_embedding_dim": dims.llm_hidden,
        "action_head_cfg.hidden_size": dims.action_hidden_size,
        "action_head_cfg.max_state_dim": cfg.max_state_dim,
        "action_head_cfg.action_dim": cfg.max_action_dim,
        "action_head_cfg.max_action_dim": cfg.max_action_dim,
        "action_head_cfg.max_num_embodiments": dims.max_num_embodiments,
        "action_head_cfg.max_seq_len": dims.max_seq_len,
        "action_head_cfg.num_target_vision_tokens": dims.num_future_tokens,
        "action_head_cfg.use_vlln": True,
        "action_head_cfg.add_pos_embed": True,
        "action_head_cfg.diffusion_model_cfg.num_layers": dims.dit_layers,
        "action_head_cfg.diffusion_model_cfg.num_attention_heads": dims.dit_heads,
        "action_head_cfg.diffusion_model_cfg.attention_head_dim": dims.dit_head_dim,
        "action_head_cfg.diffusion_model_cfg.output_dim": dims.action_hidden_size,
        "action_head_cfg.diffusion_model_cfg.cross_attention_dim": dims.llm_hidden,
        "action_head_cfg.diffusion_model_cfg.interleave_self_attention": True,
        "action_head_cfg.diffusion_model_cfg.norm_type": "ada_norm",
        "action_head_cfg.vl_self_attention_cfg.num_layers": dims.vl_layers,
        "action_head_cfg.vl_self_attention_cfg.num_attention_heads": dims.vl_heads,
        "action_head_cfg.vl_self_attention_cfg.attention_head_dim": dims.vl_head_dim,
    }
    for name, value in dims.__dict__.items():
        if name != "dropout":  # does not change any shape
            fields[f"dcvla_dims.{name}"] = value
    return fields


_MISSING = object()
_LAYER_FIELDS = ("backbone_cfg.select_layer", "dcvla_dims.llm_layers")


def _lookup(data: dict[str, Any], dotted: str) -> Any:
    node: Any = data
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return _MISSING
        node = node[part]
    return node


def check_config(model: Gr00tN15, config_path: Path) -> dict[str, Any]:
    """Read ``config.json`` and check every shape-defining field against ``model``.

    Fields absent from the file are not checked (the official file has no ``dcvla_dims``).

    Raises:
        InvalidInputError: The file is missing or not JSON.
        DatasetError: The file's model type is wrong or a field disagrees with the model (all listed).
    """
    if not config_path.is_file():
        raise InvalidInputError(
            f"{config_path}: missing (a GR00T N1.5 checkpoint directory needs config.json)"
        )
    try:
        data = json.loads(config_path.read_text())
    except json.JSONDecodeError as exc:
        raise InvalidInputError(f"{config_path}: not valid JSON: {exc}") from exc
    if data.get("model_type") not in ("gr00t_n1_5", None):
        raise DatasetError(config_path, f"model_type is {data.get('model_type')!r}, expected 'gr00t_n1_5'")
    problems = []
    for dotted, expected in _expected_fields(model).items():
        found = _lookup(data, dotted)
        if found is _MISSING or found == expected:
            continue
        if dotted in _LAYER_FIELDS and isinstance(found, int) and found > expected:
            continue  # a deeper checkpoint loads into a shallower LLM: the extra layers are ignored
        problems.append(f"{dotted} is {found!r} but the model (size {model.config.size!r}) has {expected!r}")
    if problems:
        raise DatasetError(config_path, "checkpoint does not match the model: " + "; ".join(problems))
    horizon = _lookup(data, "action_horizon")
    if horizon is not _MISSING and horizon != model.config.action_horizon:
        log.warning(
            "%s: action_horizon %s differs from backbone.action_horizon %s (weights do not depend on it)",
            config_path,
            horizon,
            model.config.action_horizon,
        )
    return data


_UNUSED = re.compile(r"backbone\.eagle_model\.(language_model\.lm_head|vision_model\.vision_model\.head)\.")
_LLM_LAYER = re.compile(r"backbone\.eagle_model\.language_model\.model\.layers\.(\d+)\.")


def is_ignored(key: str, llm_layers: int) -> bool:
    """True for official keys GR00T never uses: ``lm_head``, the SigLIP head, LLM layers >= ``llm_layers``."""
    if _UNUSED.match(key):
        return True
    layer = _LLM_LAYER.match(key)
    return layer is not None and int(layer.group(1)) >= llm_layers


def _shard_map(directory: Path) -> dict[Path, list[str]]:
    index_path = directory / INDEX_FILE
    if index_path.is_file():
        try:
            weight_map = json.loads(index_path.read_text())["weight_map"]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise InvalidInputError(
                f"{index_path}: not a safetensors index (needs 'weight_map'): {exc}"
            ) from exc
        shards: dict[Path, list[str]] = defaultdict(list)
        for key, filename in weight_map.items():
            shards[directory / filename].append(key)
        for shard in shards:
            if not shard.is_file():
                raise InvalidInputError(f"{shard}: shard listed in {index_path} is missing")
        return dict(shards)
    single = directory / SINGLE_FILE
    if single.is_file():
        with safe_open(str(single), framework="pt") as handle:
            return {single: list(handle.keys())}
    raise InvalidInputError(
        f"{directory}: no {INDEX_FILE} and no {SINGLE_FILE}: not a safetensors checkpoint"
    )


def _strip(key: str) -> str:
    for prefix in KEY_PREFIXES_STRIPPED:
        key = key.removeprefix(prefix)
    return key


def load_official_weights(model: Gr00tN15, directory: str | Path, strict: bool = False) -> LoadReport:
    """Load a local official-layout checkpoint into ``model`` (in place), tensor by tensor.

    ``lm_head`` is used for the token embeddings when the checkpoint has no ``embed_tokens`` (tied pair).

    Args:
        model: The model to fill; its dimensions must match the checkpoint's ``config.json``.
        directory: Checkpoint directory (``config.json`` + sharded or single safetensors).
        strict: Raise when any key is missing, unexpected or mis-shaped (ignored keys are fine).

    Returns:
        The load report (also logged).

    Raises:
        InvalidInputError: ``directory``, ``config.json``, the index or a shard is missing or unreadable.
        DatasetError: ``config.json`` disagrees with the model, or ``strict`` and the report is not clean.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InvalidInputError(f"{directory}: checkpoint directory does not exist")
    check_config(model, directory / CONFIG_FILE)
    targets = model.state_dict()
    report = LoadReport(missing=[], unexpected=[], loaded=0)
    seen: set[str] = set()
    shards = _shard_map(directory)
    stored_keys = {_strip(k) for keys in shards.values() for k in keys}
    tied_embeddings = EMBED_KEY not in stored_keys and LM_HEAD_KEY in stored_keys
    with torch.no_grad():
        for shard, keys in shards.items():
            with safe_open(str(shard), framework="pt") as handle:
                for stored in keys:
                    key = _strip(stored)
                    if tied_embeddings and key == LM_HEAD_KEY:
                        key = EMBED_KEY  # the tied pair's surviving tensor
                    elif is_ignored(key, model.dims.llm_layers):
                        report.ignored.append(stored)
                        continue
                    if key not in targets:
                        report.unexpected.append(stored)
                        continue
                    target = targets[key]
                    shape = tuple(handle.get_slice(stored).get_shape())
                    if shape != tuple(target.shape):
                        report.mismatched.append(f"{key}: checkpoint {shape} vs model {tuple(target.shape)}")
                        seen.add(key)
                        continue
                    target.copy_(handle.get_tensor(stored).to(dtype=target.dtype))
                    seen.add(key)
                    report.loaded += 1
    report.missing = sorted(set(targets) - seen)
    log.info("GR00T N1.5 weights from %s: %s", directory, report)
    if strict and not report.ok:
        raise DatasetError(directory, f"checkpoint does not match the model (strict load): {report}")
    return report


def save_official_checkpoint(
    model: Gr00tN15, directory: str | Path, max_shard_bytes: int = 5 * 1024**3
) -> None:
    """Write ``model`` in the official layout: ``config.json``, shards and ``model.safetensors.index.json``.

    Args:
        model: The model to save (its dtype is kept).
        directory: Output directory (created; existing files of the same names are overwritten).
        max_shard_bytes: Largest shard size; a tensor larger than this gets a shard of its own.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous() for k, v in model.state_dict().items()}
    shards: list[dict[str, torch.Tensor]] = [{}]
    size = 0
    for key, tensor in state.items():
        nbytes = tensor.numel() * tensor.element_size()
        if shards[-1] and size + nbytes > max_shard_bytes:
            shards.append({})
            size = 0
        shards[-1][key] = tensor
        size += nbytes
    weight_map = {}
    for i, shard in enumerate(shards):
        name = f"model-{i + 1:05d}-of-{len(shards):05d}.safetensors"
        save_file(shard, str(directory / name), metadata={"format": "pt"})
        weight_map.update(dict.fromkeys(shard, name))
    total = sum(t.numel() * t.element_size() for t in state.values())
    index = {"metadata": {"total_size": total}, "weight_map": weight_map}
    (directory / INDEX_FILE).write_text(json.dumps(index, indent=2) + "\n")
    (directory / CONFIG_FILE).write_text(json.dumps(official_config(model), indent=2) + "\n")
