"""Reference outputs of GR00T N1.5 from lerobot 0.4.4's vendored code, for dcvla's parity test.

Runs INSIDE the parity virtual environment (``scripts/setup_parity_env.sh``): it imports lerobot, torch,
diffusers, transformers and safetensors only, never dcvla. It builds, at tiny random-init sizes,

* ``tiny``: a whole GR00T N1.5 (``backbone.eagle_model`` = lerobot's ``Eagle25VLForConditionalGeneration``
  with a ``SiglipVisionModel`` tower, pixel shuffle, the 2-layer ``mlp1`` and a ``Qwen3ForCausalLM`` cut to
  ``select_layer`` layers; ``action_head`` = lerobot's ``FlowmatchingActionHead``) with the dimensions of
  dcvla's ``tiny`` preset, and
* ``deep``: a lone action head with 4 DiT blocks, 2 VL self-attention blocks and pairwise different widths
  (so that a swapped width cannot pass unnoticed),

re-initialises every parameter at unit gain (the official 0.02 init makes the outputs so small that an
absolute tolerance would compare nearly nothing), runs the reference code on fixed inputs and saves:

* ``OUT/reference.safetensors``: ``{case}/state_dict/{key}``, ``{case}/inputs/{name}`` and
  ``{case}/outputs/{name}`` (module outputs captured by forward hooks, named by module path:
  ``train/{module}``, ``sample/step{k}/{module}``, ``backbone/{module}``);
* ``OUT/reference.json``: the configs used (official ``config.json`` schema), seeds, versions, the list of
  hooked modules;
* ``OUT/checkpoint/``: the ``tiny`` model as an official-layout checkpoint (``config.json`` +
  ``model.safetensors``), which dcvla loads with its own ``load_official_weights``.

The flow-matching noise and times are drawn the way dcvla's ``FlowmatchingActionHead.loss`` draws them
(``randn`` then ``rand`` from one seeded ``torch.Generator``; ``tau = (0.999 - U^(1/1.5)) / 0.999``, the
exact inverse CDF of the reference's ``Beta(1.5, 1)`` time) and injected into the reference ``forward`` by
patching its ``sample_time`` and ``torch.randn``; ``get_action`` gets its initial noise the same way.

Usage::

    $DCVLA_PARITY_VENV/bin/python scripts/parity/reference_gr00t_n15.py --out /tmp/gr00t-parity
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import math
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from unittest import mock

import torch
from safetensors.torch import save_file
from torch import nn

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from lerobot.policies.groot.action_head.flow_matching_action_head import (
    FlowmatchingActionHead,
    FlowmatchingActionHeadConfig,
)
from lerobot.policies.groot.eagle2_hg_model.configuration_eagle2_5_vl import Eagle25VLConfig
from lerobot.policies.groot.eagle2_hg_model.modeling_eagle2_5_vl import (
    Eagle25VLForConditionalGeneration,
)
from lerobot.policies.groot.groot_n1 import EagleBackbone
from transformers import Qwen3Config, Qwen3ForCausalLM, SiglipVisionConfig, SiglipVisionModel
from transformers.feature_extraction_utils import BatchFeature

IMAGE_TOKEN_INDEX = 261  # dcvla's offline tokenizer puts <IMG_CONTEXT> at 256 + 5
NOISE_SEED = 1234  # generator of the flow-matching noise and times (dcvla's action_loss draws the same)
SAMPLE_NOISE_SEED = 4321  # initial noise of get_action
NUM_STEPS = 4  # Euler steps K


# ---------------------------------------------------------------------------------------------------------
# Configs in the official config.json schema
# ---------------------------------------------------------------------------------------------------------
def action_head_cfg(
    *,
    width: int,
    hidden: int,
    vl_width: int,
    dit_layers: int,
    dit_heads: int,
    vl_layers: int,
    vl_heads: int,
    future_tokens: int,
    max_state_dim: int,
    max_action_dim: int,
    horizon: int,
    dropout: float = 0.2,
) -> dict[str, Any]:
    """``action_head_cfg`` as in ``nvidia/GR00T-N1.5-3B``'s ``config.json``, at the given sizes."""
    return {
        "action_dim": max_action_dim,
        "action_horizon": horizon,
        "add_pos_embed": True,
        "backbone_embedding_dim": vl_width,
        "diffusion_model_cfg": {
            "attention_head_dim": width // dit_heads,
            "cross_attention_dim": vl_width,
            "dropout": dropout,
            "final_dropout": True,
            "interleave_self_attention": True,
            "norm_type": "ada_norm",
            "num_attention_heads": dit_heads,
            "num_layers": dit_layers,
            "output_dim": hidden,
            "positional_embeddings": None,
        },
        "hidden_size": hidden,
        "input_embedding_dim": width,
        "max_action_dim": max_action_dim,
        "max_num_embodiments": 32,
        "max_seq_len": 1024,
        "max_state_dim": max_state_dim,
        "model_dtype": "float32",
        "noise_beta_alpha": 1.5,
        "noise_beta_beta": 1.0,
        "noise_s": 0.999,
        "num_inference_timesteps": NUM_STEPS,
        "num_target_vision_tokens": future_tokens,
        "num_timestep_buckets": 1000,
        "tune_diffusion_model": True,
        "tune_projector": True,
        "use_vlln": True,
        "vl_self_attention_cfg": {
            "attention_head_dim": vl_width // vl_heads,
            "dropout": dropout,
            "final_dropout": True,
            "num_attention_heads": vl_heads,
            "num_layers": vl_layers,
            "positional_embeddings": None,
        },
    }


# dcvla's `tiny` preset (backbones/gr00t_n15/dims.py), written out: this script never imports dcvla.
TINY_VISION = {
    "hidden_size": 32,
    "intermediate_size": 64,
    "num_hidden_layers": 2,
    "num_attention_heads": 2,
    "image_size": 56,
    "patch_size": 14,
    "num_channels": 3,
    "hidden_act": "gelu_pytorch_tanh",
    "layer_norm_eps": 1e-6,
    "attention_dropout": 0.0,
    "model_type": "siglip_vision_model",
}
TINY_TEXT = {
    "architectures": ["Qwen3ForCausalLM"],
    "vocab_size": 320,
    "hidden_size": 64,
    "intermediate_size": 128,
    "num_hidden_layers": 3,  # one more than select_layer: the reference pops it, as the official code does
    "num_attention_heads": 4,
    "num_key_value_heads": 2,
    "head_dim": 16,
    "hidden_act": "silu",
    "max_position_embeddings": 4096,
    "rms_norm_eps": 1e-6,
    "rope_theta": 1_000_000.0,
    "attention_bias": False,
    "attention_dropout": 0.0,
    "tie_word_embeddings": False,
    "use_sliding_window": False,
}
TINY_SELECT_LAYER = 2
TINY_HEAD = action_head_cfg(
    width=64,
    hidden=64,
    vl_width=64,
    dit_layers=2,
    dit_heads=4,
    vl_layers=1,
    vl_heads=4,
    future_tokens=4,
    max_state_dim=64,
    max_action_dim=32,
    horizon=16,
)
# Action head only; every width differs: DiT 48 (4 x 12), encoder/decoder hidden 40, VL width 32 (2 x 16).
DEEP_HEAD = action_head_cfg(
    width=48,
    hidden=40,
    vl_width=32,
    dit_layers=4,
    dit_heads=4,
    vl_layers=2,
    vl_heads=2,
    future_tokens=3,
    max_state_dim=20,
    max_action_dim=12,
    horizon=10,
)


# ---------------------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------------------
def unit_gain_init(module: nn.Module, seed: int) -> None:
    """Re-initialise every parameter deterministically at unit gain (in ``named_parameters`` order).

    Matrices (and the ``(E, in, out)`` embodiment weights ``W``) get ``N(0, 1/fan_in)``, norm weights
    ``1 + N(0, 0.1^2)``, biases ``N(0, 0.1^2)``.
    """
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, param in module.named_parameters():
            noise = torch.randn(param.shape, generator=gen, dtype=torch.float32)
            if name.endswith(".W"):
                param.copy_(noise / math.sqrt(param.shape[1]))
            elif param.ndim >= 2:
                param.copy_(noise / math.sqrt(math.prod(param.shape[1:])))
            elif name.endswith("weight"):
                param.copy_(1.0 + 0.1 * noise)
            else:
                param.copy_(0.1 * noise)


def head_module_names(cfg: dict[str, Any]) -> list[str]:
    """Module paths (official names) whose outputs are compared in the action head."""
    names = [
        "action_head.vlln",
        "action_head.vl_self_attention",
        "action_head.state_encoder",
        "action_head.action_encoder",
        "action_head.position_embedding",
        "action_head.model",
        "action_head.model.timestep_encoder",
        "action_head.action_decoder",
    ]
    for i in range(cfg["vl_self_attention_cfg"]["num_layers"]):
        names.append(f"action_head.vl_self_attention.transformer_blocks.{i}")
    for i in range(cfg["diffusion_model_cfg"]["num_layers"]):
        block = f"action_head.model.transformer_blocks.{i}"
        names += [block, f"{block}.norm1", f"{block}.attn1", f"{block}.ff"]
    return names


BACKBONE_MODULES = ["backbone.eagle_model.vision_model", "backbone.eagle_model.mlp1"]


def _tensor_of(output: Any) -> torch.Tensor:
    if isinstance(output, torch.Tensor):
        return output
    if hasattr(output, "last_hidden_state"):
        return output.last_hidden_state
    return output[0]


@contextmanager
def capture(root: nn.Module, names: list[str], store: dict[str, torch.Tensor], tag: Callable[[], str]):
    """Record the output of each named submodule of ``root`` into ``store[f"{tag()}/{name}"]``."""
    modules = dict(root.named_modules())
    handles = []
    for name in names:

        def hook(_module: nn.Module, _args: Any, output: Any, name: str = name) -> None:
            store[f"{tag()}/{name}"] = _tensor_of(output).detach().clone()

        handles.append(modules[name].register_forward_hook(hook))
    try:
        yield
    finally:
        for handle in handles:
            handle.remove()


@contextmanager
def fixed_randn(value: torch.Tensor) -> Iterator[None]:
    """Make ``torch.randn`` return ``value`` (the reference draws its noise with it)."""
    with mock.patch.object(torch, "randn", lambda *args, **kwargs: value.clone()):
        yield


def flow_noise_and_time(shape: tuple[int, ...], seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Noise ``(B, H, A)`` and times ``(B,)`` drawn as dcvla's loss draws them from a seeded generator."""
    gen = torch.Generator().manual_seed(seed)
    noise = torch.randn(shape, generator=gen)
    uniform = torch.rand(shape[0], generator=gen)
    return noise, (0.999 - uniform.pow(1.0 / 1.5)) / 0.999


class Gr00tLike(nn.Module):
    """Holder giving the official key prefixes ``backbone.`` and ``action_head.``."""

    def __init__(self, backbone: nn.Module | None, action_head: nn.Module) -> None:
        super().__init__()
        if backbone is not None:
            self.backbone = backbone
        self.action_head = action_head


def build_head(cfg: dict[str, Any]) -> FlowmatchingActionHead:
    """The reference ``FlowmatchingActionHead`` from an official ``action_head_cfg``."""
    return FlowmatchingActionHead(FlowmatchingActionHeadConfig(**cfg))


def build_backbone() -> EagleBackbone:
    """The reference ``EagleBackbone`` at the tiny sizes, without its hub-dependent ``__init__``.

    ``EagleBackbone.__init__`` reads the Eagle config from a hub cache; here the same object is assembled by
    hand: the vendored ``Eagle25VLForConditionalGeneration`` (given its towers, because its own constructor
    forces flash-attention on SigLIP), no ``eagle_linear`` projection (N1.5's ``project_to_dim`` is null)
    and the LLM cut to ``select_layer`` layers exactly as ``__init__`` does it.
    """
    config = Eagle25VLConfig(
        vision_config=dict(TINY_VISION),
        text_config=dict(TINY_TEXT),
        select_layer=-1,
        force_image_size=TINY_VISION["image_size"],
        downsample_ratio=0.5,
        use_pixel_shuffle=True,
        mlp_connector_layers=2,
        image_token_index=IMAGE_TOKEN_INDEX,
        _attn_implementation="sdpa",
    )
    vision = SiglipVisionModel(SiglipVisionConfig(**TINY_VISION, attn_implementation="sdpa"))
    text_cfg = {k: v for k, v in TINY_TEXT.items() if k != "architectures"}
    language = Qwen3ForCausalLM(Qwen3Config(**text_cfg, attn_implementation="sdpa"))
    eagle = Eagle25VLForConditionalGeneration(config, vision_model=vision, language_model=language)
    backbone = EagleBackbone.__new__(EagleBackbone)
    nn.Module.__init__(backbone)
    backbone.eagle_model = eagle
    backbone.eagle_linear = nn.Identity()
    while len(backbone.eagle_model.language_model.model.layers) > TINY_SELECT_LAYER:
        backbone.eagle_model.language_model.model.layers.pop(-1)
    backbone.select_layer = TINY_SELECT_LAYER
    backbone.tune_llm, backbone.tune_visual = False, True
    return backbone


def run_head(
    model: Gr00tLike,
    cfg: dict[str, Any],
    features: torch.Tensor,
    mask: torch.Tensor,
    inputs: dict[str, torch.Tensor],
    outputs: dict[str, torch.Tensor],
    prefix: str = "",
) -> None:
    """Training forward (fixed noise and time) and ``get_action`` (fixed initial noise) of the head.

    Output names are ``{prefix}train/...`` and ``{prefix}sample/...``.
    """
    head: FlowmatchingActionHead = model.action_head
    names = head_module_names(cfg)
    batch, horizon, action_dim = inputs["actions"].shape
    noise, tau = flow_noise_and_time((batch, horizon, action_dim), NOISE_SEED)
    inputs["noise"], inputs["tau"] = noise, tau
    action_input = {
        "state": inputs["state"],
        "action": inputs["actions"],
        "action_mask": inputs["action_mask"],
        "embodiment_id": inputs["embodiment_id"],
    }
    head.sample_time = lambda *_args, **_kwargs: tau.clone()  # type: ignore[method-assign]
    with torch.no_grad(), fixed_randn(noise), capture(model, names, outputs, lambda: f"{prefix}train"):
        result = head(
            BatchFeature(data={"backbone_features": features, "backbone_attention_mask": mask}),
            BatchFeature(data=dict(action_input)),
        )
    outputs[f"{prefix}train/loss"] = result["loss"].detach().reshape(1)
    outputs[f"{prefix}train/t_discretized"] = (tau * head.num_timestep_buckets).long()
    noisy = (1 - tau[:, None, None]) * noise + tau[:, None, None] * inputs["actions"]
    outputs[f"{prefix}train/noisy_actions"] = noisy
    outputs[f"{prefix}train/velocity_target"] = inputs["actions"] - noise
    outputs[f"{prefix}train/pred_velocity"] = outputs[f"{prefix}train/action_head.action_decoder"][
        :, -horizon:
    ]

    init = torch.randn(
        (batch, horizon, action_dim), generator=torch.Generator().manual_seed(SAMPLE_NOISE_SEED)
    )
    inputs["sample_noise"] = init
    calls = {"n": 0}

    def step_tag() -> str:
        return f"{prefix}sample/step{calls['n']}"

    def count(*_args: Any) -> None:
        calls["n"] += 1

    with torch.no_grad(), fixed_randn(init), capture(model, names, outputs, step_tag):
        # Registered after the capture hooks, so it fires after them: each step's outputs get its own tag.
        counter = head.action_decoder.register_forward_hook(count)
        try:
            sampled = head.get_action(
                BatchFeature(data={"backbone_features": features, "backbone_attention_mask": mask}),
                BatchFeature(data={"state": inputs["state"], "embodiment_id": inputs["embodiment_id"]}),
            )
        finally:
            counter.remove()
    outputs[f"{prefix}sample/action_pred"] = sampled["action_pred"]


def tiny_case(seed: int) -> tuple[Gr00tLike, dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """The whole tiny model: Eagle backbone, then the action head on the backbone's features."""
    torch.manual_seed(seed)
    model = Gr00tLike(build_backbone(), build_head(TINY_HEAD)).eval()
    unit_gain_init(model, seed)
    gen = torch.Generator().manual_seed(seed + 1)
    batch, views, side = 3, 2, TINY_VISION["image_size"]
    tokens_per_view = (side // TINY_VISION["patch_size"]) ** 2 // 4
    images = torch.randint(0, 256, (batch, views, 3, side, side), dtype=torch.uint8, generator=gen)
    pixel_values = ((images.flatten(0, 1).float() / 255.0) - 0.5) / 0.5
    # [text 5 | image view 0 | text 3 | image view 1 | text 6], text ids below the special tokens
    segments = [5, -1, 3, -1, 6]
    rows = []
    for _ in range(batch):
        row = []
        for seg in segments:
            if seg < 0:
                row.append(torch.full((tokens_per_view,), IMAGE_TOKEN_INDEX))
            else:
                row.append(torch.randint(0, 256, (seg,), generator=gen))
        rows.append(torch.cat(row))
    input_ids = torch.stack(rows)
    attention_mask = torch.ones_like(input_ids)
    inputs: dict[str, torch.Tensor] = {
        "images": images,
        "pixel_values": pixel_values,
        "input_ids": input_ids,
        "attention_mask": attention_mask,
    }
    outputs: dict[str, torch.Tensor] = {}
    backbone: EagleBackbone = model.backbone
    with torch.no_grad(), capture(model, BACKBONE_MODULES, outputs, lambda: "backbone"):
        vl = backbone(
            BatchFeature(
                data={
                    "eagle_pixel_values": pixel_values,
                    "eagle_input_ids": input_ids,
                    "eagle_attention_mask": attention_mask,
                    "eagle_image_sizes": torch.tensor([[side, side]] * batch * views),
                }
            )
        )
    outputs["backbone/features"] = vl["backbone_features"]
    # Left padding in row 1 (3 pad tokens replace its first text tokens); compared at real positions only.
    padded_mask = attention_mask.clone()
    padded_mask[1, :3] = 0
    padded_ids = input_ids.clone()
    padded_ids[1, :3] = 0
    inputs["input_ids_padded"], inputs["attention_mask_padded"] = padded_ids, padded_mask
    with torch.no_grad():
        vl_padded = backbone(
            BatchFeature(
                data={
                    "eagle_pixel_values": pixel_values,
                    "eagle_input_ids": padded_ids,
                    "eagle_attention_mask": padded_mask,
                    "eagle_image_sizes": torch.tensor([[side, side]] * batch * views),
                }
            )
        )
    outputs["backbone_padded/features"] = vl_padded["backbone_features"]

    horizon, state_dim, action_dim = TINY_HEAD["action_horizon"], 9, 7
    state = torch.zeros(batch, 1, TINY_HEAD["max_state_dim"])
    state[..., :state_dim] = torch.randn(batch, 1, state_dim, generator=gen)
    actions = torch.zeros(batch, horizon, TINY_HEAD["max_action_dim"])
    actions[..., :action_dim] = torch.randn(batch, horizon, action_dim, generator=gen).clamp(-1, 1)
    action_is_pad = torch.zeros(batch, horizon, dtype=torch.bool)
    action_is_pad[2, -4:] = True
    action_mask = (~action_is_pad)[..., None] & (torch.arange(TINY_HEAD["max_action_dim"]) < action_dim)
    inputs.update(
        state=state,
        actions=actions,
        action_is_pad=action_is_pad,
        action_mask=action_mask.float(),
        embodiment_id=torch.tensor([31, 3, 31]),
        state_dim=torch.tensor([state_dim]),
        action_dim=torch.tensor([action_dim]),
    )
    run_head(model, TINY_HEAD, vl["backbone_features"], vl["backbone_attention_mask"], inputs, outputs)
    # A padded batch as the official pipeline trains on it: row 1's prompt left-padded (the head sees the
    # LLM's states at the padding, unmasked) and row 2's last 4 steps past the episode end, kept in the loss
    # (GR00T's action_mask covers the whole horizon; only the padded action dims are masked).
    official_mask = (torch.arange(TINY_HEAD["max_action_dim"]) < action_dim).expand(batch, horizon, -1)
    padded_inputs = {**inputs, "action_mask": official_mask.float()}
    run_head(
        model,
        TINY_HEAD,
        vl_padded["backbone_features"],
        vl_padded["backbone_attention_mask"],
        padded_inputs,
        outputs,
        prefix="padded/",
    )
    return model, inputs, outputs


def deep_case(seed: int) -> tuple[Gr00tLike, dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """The deep action head alone, on random VL features (one embodiment id for the whole batch)."""
    torch.manual_seed(seed)
    model = Gr00tLike(None, build_head(DEEP_HEAD)).eval()
    unit_gain_init(model, seed)
    gen = torch.Generator().manual_seed(seed + 1)
    batch, length, horizon = 2, 11, DEEP_HEAD["action_horizon"]
    features = torch.randn(batch, length, DEEP_HEAD["backbone_embedding_dim"], generator=gen)
    mask = torch.ones(batch, length, dtype=torch.long)
    state = torch.randn(batch, 1, DEEP_HEAD["max_state_dim"], generator=gen)
    actions = torch.randn(batch, horizon, DEEP_HEAD["max_action_dim"], generator=gen).clamp(-1, 1)
    inputs: dict[str, torch.Tensor] = {
        "features": features,
        "attention_mask": mask,
        "state": state,
        "actions": actions,
        "action_is_pad": torch.zeros(batch, horizon, dtype=torch.bool),
        "action_mask": torch.ones_like(actions),
        "embodiment_id": torch.tensor([5, 5]),
    }
    outputs: dict[str, torch.Tensor] = {}
    run_head(model, DEEP_HEAD, features, mask, inputs, outputs)
    return model, inputs, outputs


def beta_time_samples(count: int, seed: int) -> torch.Tensor:
    """``count`` flow times from the reference's own ``sample_time`` (``Beta(1.5, 1)``)."""
    torch.manual_seed(seed)
    return build_head(DEEP_HEAD).sample_time(count, torch.device("cpu"), torch.float32)


def official_config(head_cfg: dict[str, Any], select_layer: int) -> dict[str, Any]:
    """Top-level ``config.json`` of the tiny checkpoint in the official ``gr00t_n1_5`` schema."""
    return {
        "action_dim": head_cfg["action_dim"],
        "action_head_cfg": head_cfg,
        "action_horizon": head_cfg["action_horizon"],
        "architectures": ["GR00T_N1_5"],
        "backbone_cfg": {
            "eagle_path": "NVEagle/eagle_er-qwen3_1_7B-Siglip2_400M_stage1_5_128gpu_er_v7_1mlp_nops",
            "load_bf16": False,
            "project_to_dim": None,
            "reproject_vision": False,
            "select_layer": select_layer,
            "tune_llm": False,
            "tune_visual": True,
            "use_flash_attention": True,
        },
        "compute_dtype": "float32",
        "model_dtype": "float32",
        "model_type": "gr00t_n1_5",
    }


def _versions() -> dict[str, str]:
    names = ["lerobot", "torch", "torchvision", "transformers", "diffusers", "safetensors"]
    found = {}
    for name in names:
        try:
            found[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            found[name] = "absent"
    found["python"] = sys.version.split()[0]
    return found


def main(argv: list[str] | None = None) -> int:
    """Build both cases, run the reference code and write the files described in the module docstring."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, required=True, help="output directory (created)")
    parser.add_argument("--seed", type=int, default=0, help="parameter and input seed")
    args = parser.parse_args(argv)
    torch.set_num_threads(min(2, torch.get_num_threads()))
    args.out.mkdir(parents=True, exist_ok=True)

    tensors: dict[str, torch.Tensor] = {}
    for case, build in (("tiny", tiny_case), ("deep", deep_case)):
        model, inputs, outputs = build(args.seed)
        state = {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()}
        for group, values in (("state_dict", state), ("inputs", inputs), ("outputs", outputs)):
            for name, value in values.items():
                tensors[f"{case}/{group}/{name}"] = value.detach().clone().contiguous()
        if case == "tiny":
            checkpoint = args.out / "checkpoint"
            checkpoint.mkdir(exist_ok=True)
            save_file(state, str(checkpoint / "model.safetensors"))
            config = official_config(TINY_HEAD, TINY_SELECT_LAYER)
            (checkpoint / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    tensors["beta_times"] = beta_time_samples(20_000, args.seed + 7)
    save_file(tensors, str(args.out / "reference.safetensors"))
    meta = {
        "seed": args.seed,
        "noise_seed": NOISE_SEED,
        "sample_noise_seed": SAMPLE_NOISE_SEED,
        "num_steps": NUM_STEPS,
        "image_token_index": IMAGE_TOKEN_INDEX,
        "versions": _versions(),
        "cases": {
            "tiny": {
                "action_head_cfg": TINY_HEAD,
                "vision_config": TINY_VISION,
                "text_config": TINY_TEXT,
                "select_layer": TINY_SELECT_LAYER,
                "head_modules": head_module_names(TINY_HEAD),
                "backbone_modules": BACKBONE_MODULES,
            },
            "deep": {"action_head_cfg": DEEP_HEAD, "head_modules": head_module_names(DEEP_HEAD)},
        },
    }
    (args.out / "reference.json").write_text(json.dumps(meta, indent=2) + "\n")
    print(f"wrote {len(tensors)} tensors to {args.out / 'reference.safetensors'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
