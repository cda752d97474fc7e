"""The lerobot side of ``dcvla bench peer``: lerobot 0.4.4's GR00T N1.5 timed on request.

Runs INSIDE the parity virtual environment (``scripts/setup_parity_env.sh``) as a long-lived worker of
``framework/perf/peer.py``; it imports lerobot, torch and transformers, never dcvla. It speaks JSON lines:
one request per stdin line, one reply per stdout line (anything lerobot prints goes to stderr).

* ``{"cmd": "setup", "dims": {...}, "batch": B, "views": V, "input_ids": [[...]], ...}`` builds, at the
  given dimensions (dcvla's ``Gr00tN15Dims`` fields, sent by the driver), lerobot's ``EagleBackbone``
  (the vendored ``Eagle25VLForConditionalGeneration``: SigLIP tower, pixel shuffle, ``mlp1``, Qwen3 cut to
  ``select_layer`` layers) and ``FlowmatchingActionHead``, every part trainable, and lerobot's own AdamW
  (``GrootConfig.get_optimizer_preset().build``: ``torch.optim.AdamW``). Reply: ``{"ready": true, ...}``.
* ``{"cmd": "time", "figure": "train" | "chunk", "iters": K}`` runs K training steps (backbone + head
  forward with the flow-matching loss, backward, optimizer step) or K action chunks (backbone forward +
  ``get_action`` with ``num_inference_timesteps`` Euler steps, under ``torch.no_grad``) and replies
  ``{"times_s": [K seconds]}``.
* ``{"cmd": "quit"}`` ends the process.

A failing request is answered with ``{"error": "..."}``.

Usage (what the driver runs)::

    $DCVLA_PARITY_VENV/bin/python scripts/parity/peer_gr00t_n15.py
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import json
import os
import sys
import time
import traceback
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import torch
from torch import nn

# The reply channel: lerobot prints (e.g. "Tune backbone llm") must not reach the driver's pipe.
REPLIES = sys.stdout
sys.stdout = sys.stderr

from lerobot.policies.groot.action_head.flow_matching_action_head import (  # noqa: E402
    FlowmatchingActionHead,
    FlowmatchingActionHeadConfig,
)
from lerobot.policies.groot.configuration_groot import GrootConfig  # noqa: E402
from lerobot.policies.groot.eagle2_hg_model.configuration_eagle2_5_vl import (  # noqa: E402
    Eagle25VLConfig,
)
from lerobot.policies.groot.eagle2_hg_model.modeling_eagle2_5_vl import (  # noqa: E402
    Eagle25VLForConditionalGeneration,
)
from lerobot.policies.groot.groot_n1 import EagleBackbone  # noqa: E402
from transformers import (  # noqa: E402
    Qwen3Config,
    Qwen3ForCausalLM,
    SiglipVisionConfig,
    SiglipVisionModel,
)
from transformers.feature_extraction_utils import BatchFeature  # noqa: E402


def head_config(dims: dict[str, Any], setup: dict[str, Any]) -> FlowmatchingActionHeadConfig:
    """The action-head config of lerobot (the official ``action_head_cfg`` schema) at ``dims``."""
    width, vl_width = dims["input_embedding_dim"], dims["llm_hidden"]
    return FlowmatchingActionHeadConfig(
        action_dim=setup["max_action_dim"],
        action_horizon=setup["horizon"],
        add_pos_embed=True,
        backbone_embedding_dim=vl_width,
        diffusion_model_cfg={
            "attention_head_dim": dims["dit_head_dim"],
            "cross_attention_dim": vl_width,
            "dropout": dims["dropout"],
            "final_dropout": True,
            "interleave_self_attention": True,
            "norm_type": "ada_norm",
            "num_attention_heads": dims["dit_heads"],
            "num_layers": dims["dit_layers"],
            "output_dim": dims["action_hidden_size"],
            "positional_embeddings": None,
        },
        hidden_size=dims["action_hidden_size"],
        input_embedding_dim=width,
        max_action_dim=setup["max_action_dim"],
        max_num_embodiments=dims["max_num_embodiments"],
        max_seq_len=dims["max_seq_len"],
        max_state_dim=setup["max_state_dim"],
        model_dtype="float32",
        num_inference_timesteps=setup["num_steps"],
        num_target_vision_tokens=dims["num_future_tokens"],
        tune_diffusion_model=True,
        tune_projector=True,
        use_vlln=True,
        vl_self_attention_cfg={
            "attention_head_dim": dims["vl_head_dim"],
            "dropout": dims["dropout"],
            "final_dropout": True,
            "num_attention_heads": dims["vl_heads"],
            "num_layers": dims["vl_layers"],
            "positional_embeddings": None,
        },
    )


def build_backbone(dims: dict[str, Any], image_token_index: int) -> EagleBackbone:
    """The ``EagleBackbone`` of lerobot at ``dims``, assembled as its ``__init__`` does without the hub read.

    (``EagleBackbone.__init__`` reads the Eagle config from the hub cache; the object is built by hand
    from the vendored classes, the LLM cut to ``select_layer`` layers the way ``__init__`` cuts it.)
    """
    vision = {
        "hidden_size": dims["vision_hidden"],
        "intermediate_size": dims["vision_intermediate"],
        "num_hidden_layers": dims["vision_layers"],
        "num_attention_heads": dims["vision_heads"],
        "image_size": dims["image_size"],
        "patch_size": dims["patch_size"],
        "num_channels": 3,
        "hidden_act": "gelu_pytorch_tanh",
        "layer_norm_eps": 1e-6,
        "attention_dropout": 0.0,
        "model_type": "siglip_vision_model",
    }
    text = {
        "vocab_size": dims["vocab_size"],
        "hidden_size": dims["llm_hidden"],
        "intermediate_size": dims["llm_intermediate"],
        "num_hidden_layers": dims["llm_layers"] + 1,  # one more, popped below as the official code does
        "num_attention_heads": dims["llm_heads"],
        "num_key_value_heads": dims["llm_kv_heads"],
        "head_dim": dims["llm_head_dim"],
        "hidden_act": "silu",
        "max_position_embeddings": dims["max_position_embeddings"],
        "rms_norm_eps": dims["rms_norm_eps"],
        "rope_theta": dims["rope_theta"],
        "attention_bias": False,
        "attention_dropout": 0.0,
        "tie_word_embeddings": False,
        "use_sliding_window": False,
    }
    config = Eagle25VLConfig(
        vision_config=dict(vision),
        text_config={**text, "architectures": ["Qwen3ForCausalLM"]},
        select_layer=-1,
        force_image_size=dims["image_size"],
        downsample_ratio=dims["downsample_ratio"],
        use_pixel_shuffle=dims["use_pixel_shuffle"],
        mlp_connector_layers=dims["mlp_connector_layers"],
        image_token_index=image_token_index,
        _attn_implementation="sdpa",
    )
    tower = SiglipVisionModel(SiglipVisionConfig(**vision, attn_implementation="sdpa"))
    language = Qwen3ForCausalLM(Qwen3Config(**text, attn_implementation="sdpa"))
    eagle = Eagle25VLForConditionalGeneration(config, vision_model=tower, language_model=language)
    backbone = EagleBackbone.__new__(EagleBackbone)
    nn.Module.__init__(backbone)
    backbone.eagle_model = eagle
    backbone.eagle_linear = nn.Identity()  # N1.5: project_to_dim null
    while len(backbone.eagle_model.language_model.model.layers) > dims["llm_layers"]:
        backbone.eagle_model.language_model.model.layers.pop(-1)
    backbone.select_layer = dims["llm_layers"]
    backbone.set_trainable_parameters(tune_llm=True, tune_visual=True)
    return backbone


class Subject:
    """lerobot's GR00T N1.5 parts, their optimizer and one fixed batch.

    Args:
        setup: The ``setup`` request (dims, batch, views, token ids, widths, seed, precision).
    """

    def __init__(self, setup: dict[str, Any]) -> None:
        dims = setup["dims"]
        torch.manual_seed(setup["seed"])
        self.backbone = build_backbone(dims, setup["image_token_index"])
        self.head = FlowmatchingActionHead(head_config(dims, setup))
        self.modules = nn.ModuleList([self.backbone, self.head])
        self.modules.requires_grad_(True)
        groot = GrootConfig()  # lerobot's own optimizer preset for GR00T (AdamW)
        self.optimizer = groot.get_optimizer_preset().build(
            [p for p in self.modules.parameters() if p.requires_grad]
        )
        self.precision = setup["precision"]
        gen = torch.Generator().manual_seed(setup["seed"] + 1)
        batch, views, side = setup["batch"], setup["views"], dims["image_size"]
        images = torch.randint(0, 256, (batch * views, 3, side, side), dtype=torch.uint8, generator=gen)
        input_ids = torch.tensor(setup["input_ids"], dtype=torch.long)
        state = torch.zeros(batch, 1, setup["max_state_dim"])
        state[..., : setup["state_dim"]] = torch.randn(batch, 1, setup["state_dim"], generator=gen)
        actions = torch.zeros(batch, setup["horizon"], setup["max_action_dim"])
        real = torch.randn(batch, setup["horizon"], setup["action_dim"], generator=gen).clamp(-1, 1)
        actions[..., : setup["action_dim"]] = real
        dim_ok = torch.arange(setup["max_action_dim"]) < setup["action_dim"]
        embodiment = torch.full((batch,), setup["embodiment_id"], dtype=torch.long)
        # What lerobot's processor hands the model: SigLIP-normalized pixels, token ids, padded state.
        self.vl_input = {
            "eagle_pixel_values": ((images.float() / 255.0) - 0.5) / 0.5,
            "eagle_input_ids": input_ids,
            "eagle_attention_mask": torch.ones_like(input_ids),
            "eagle_image_sizes": torch.tensor([[side, side]] * batch * views),
        }
        self.train_input = {
            "state": state,
            "action": actions,
            "action_mask": dim_ok.expand(batch, setup["horizon"], -1).float(),
            "embodiment_id": embodiment,
        }
        self.chunk_input = {"state": state, "embodiment_id": embodiment}
        self.parameters = sum(p.numel() for p in self.modules.parameters())

    def autocast(self) -> contextlib.AbstractContextManager:
        """bf16 autocast for precision ``bf16`` (as accelerate's mixed precision), else nothing."""
        if self.precision == "bf16":
            return torch.autocast("cpu", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def train_step(self) -> None:
        """Forward (backbone + flow-matching loss), backward, AdamW step."""
        self.modules.train()
        with self.autocast():
            vl = self.backbone(BatchFeature(data=dict(self.vl_input)))
            loss = self.head(vl, BatchFeature(data=dict(self.train_input)))["loss"]
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()

    def chunk(self) -> torch.Tensor:
        """One action chunk: backbone forward, then ``get_action`` (its Euler steps)."""
        self.modules.eval()
        with torch.no_grad(), self.autocast():
            vl = self.backbone(BatchFeature(data=dict(self.vl_input)))
            return self.head.get_action(vl, BatchFeature(data=dict(self.chunk_input)))["action_pred"]


def versions() -> dict[str, str]:
    """Versions of the packages that make up the peer."""
    found = {}
    for name in ("lerobot", "torch", "transformers", "diffusers"):
        try:
            found[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            found[name] = "absent"
    found["python"] = sys.version.split()[0]
    return found


def handle(request: dict[str, Any], state: dict[str, Any]) -> dict[str, Any] | None:
    """Answer one request (None: quit)."""
    cmd = request.get("cmd")
    if cmd == "quit":
        return None
    if cmd == "setup":
        torch.set_num_threads(int(request["threads"]))
        state["subject"] = None
        state["subject"] = Subject(request)
        return {
            "ready": True,
            "side": "lerobot",
            "parameters": state["subject"].parameters,
            "threads": torch.get_num_threads(),
            "versions": versions(),
        }
    if cmd == "time":
        subject: Subject | None = state.get("subject")
        if subject is None:
            return {"error": "'time' before 'setup'"}
        work = {"train": subject.train_step, "chunk": subject.chunk}.get(request.get("figure"))
        if work is None:
            return {"error": f"unknown figure {request.get('figure')!r} (expected 'train' or 'chunk')"}
        times = []
        for _ in range(int(request["iters"])):
            start = time.perf_counter()
            work()
            times.append(time.perf_counter() - start)
        return {"times_s": times}
    return {"error": f"unknown cmd {cmd!r} (expected setup, time or quit)"}


def main() -> int:
    """Serve requests from stdin until ``quit`` or end of input."""
    state: dict[str, Any] = {}
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            reply = handle(json.loads(line), state)
        except Exception as exc:  # reported to the driver, which quotes this process's stderr
            traceback.print_exc()
            reply = {"error": f"{type(exc).__name__}: {exc}"}
        if reply is None:
            break
        REPLIES.write(json.dumps(reply) + "\n")
        REPLIES.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
