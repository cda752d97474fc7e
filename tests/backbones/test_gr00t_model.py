"""Config, dimension presets, shapes of every size, the prompt layout and the official module layout."""

from __future__ import annotations

import dataclasses
import inspect
import math
import re

import pytest
import torch
from pydantic import ValidationError

import backbones
from backbones.gr00t_n15 import config as config_module
from backbones.gr00t_n15.action_head import sinusoidal_encoding
from backbones.gr00t_n15.config import Gr00tN15Config
from backbones.gr00t_n15.dims import PRESETS, Gr00tN15Dims, resolve_dims
from backbones.gr00t_n15.dit import timestep_embedding
from backbones.gr00t_n15.prompt import PromptBuilder
from backbones.gr00t_n15.tokenizer import IMAGE_CONTEXT, build_offline_tokenizer
from backbones.gr00t_n15.vlm import pixel_shuffle
from framework.core.hooks import HookInputs
from framework.core.registry import BACKBONES

# --------------------------------------------------------------------------------------------------------
# Config and presets
# --------------------------------------------------------------------------------------------------------


def test_importing_backbones_registers_the_config():
    assert backbones is not None
    assert BACKBONES.get("gr00t_n15") is Gr00tN15Config
    assert Gr00tN15Config.registry_name == "gr00t_n15"


def test_config_is_strict_and_dumps_with_type_first():
    with pytest.raises(ValidationError):
        Gr00tN15Config(size="huge")
    with pytest.raises(ValidationError):
        Gr00tN15Config(tune_llm=1)  # strict: no int -> bool coercion
    with pytest.raises(ValidationError):
        Gr00tN15Config(num_inference_step=4)  # unknown key
    dumped = Gr00tN15Config(size="tiny", select_layer=1).dump()
    assert next(iter(dumped)) == "type" and dumped["type"] == "gr00t_n15"
    assert Gr00tN15Config(**dumped) == Gr00tN15Config(size="tiny", select_layer=1)
    assert Gr00tN15Config().size == "small" and Gr00tN15Config().num_inference_steps == 4


def test_every_config_field_has_a_comment():
    source = inspect.getsource(config_module.Gr00tN15Config).splitlines()
    lines = {}
    for index, line in enumerate(source):
        match = re.match(r"    (\w+): .+ = ", line)
        if match:
            lines[match.group(1)] = (line, source[index - 1])
    # `type` is RegisteredConfig's (commented there), filled from the registry key
    assert set(lines) == set(Gr00tN15Config.model_fields) - {"type"}
    for name, (line, previous) in lines.items():
        assert "#" in line or previous.strip().startswith("#"), name


def test_presets_are_consistent_and_overrides_apply():
    tiny = PRESETS["tiny"]
    assert tiny.tokens_per_image == 4 and tiny.connector_in_dim == 4 * tiny.vision_hidden
    n15 = PRESETS["n1.5"]
    assert (n15.llm_hidden, n15.llm_layers, n15.tokens_per_image, n15.connector_in_dim) == (
        2048,
        12,
        256,
        1152,
    )
    assert (n15.dit_layers, n15.dit_heads * n15.dit_head_dim, n15.num_future_tokens) == (16, 1536, 32)
    dims = resolve_dims(
        Gr00tN15Config(
            size="tiny", select_layer=1, dropout=0.1, mlp_connector_layers=1, use_pixel_shuffle=False
        )
    )
    assert (dims.llm_layers, dims.dropout, dims.mlp_connector_layers, dims.tokens_per_image) == (
        1,
        0.1,
        1,
        16,
    )
    with pytest.raises(ValueError, match="dit_heads"):
        dataclasses.replace(tiny, dit_heads=3)
    with pytest.raises(ValueError, match="vl_heads"):
        Gr00tN15Dims(**{**tiny.__dict__, "vl_head_dim": 8})


# --------------------------------------------------------------------------------------------------------
# Shapes
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("size", "width", "tokens_per_view"), [("tiny", 64, 4), ("small", 256, 16)])
def test_shapes_of_the_cpu_sizes(size, width, tokens_per_view, make_batch):
    torch.manual_seed(0)
    model = Gr00tN15Config(size=size).build().train()
    assert model.hidden_size == width and model.tokens_per_image == tokens_per_view
    batch = make_batch(batch=2, views=3, hw=48)  # any input size: resized inside
    hooks = HookInputs(video_tokens=torch.randn(2, 5, width), query_tokens=torch.randn(2, 3, width))
    vl = model.encode(batch.images, batch.instructions, hooks=hooks)
    assert vl.phi.shape[0] == 2 and vl.phi.shape[2] == width
    assert vl.psi.shape == (2, 5, width) and vl.z.shape == (2, 3, width)
    assert vl.phi_mask.dtype == torch.bool and vl.phi_mask.shape == vl.phi.shape[:2]
    # Every real row holds its 3 * tokens_per_view image tokens among the phi tokens.
    assert vl.phi_mask.sum(1).min() > 3 * tokens_per_view
    loss = model.action_loss(vl, batch.state, batch.actions, batch.action_is_pad, batch.embodiment_id)
    assert loss.shape == () and torch.isfinite(loss)
    loss.backward()
    model.eval()
    with torch.no_grad():
        actions = model.sample_actions(vl, batch.state, batch.embodiment_id, action_dim=7)
    assert actions.shape == (2, 16, 7) and actions.dtype == torch.float32 and torch.isfinite(actions).all()


def test_non_square_images_and_bf16_autocast(build_tiny, make_batch):
    model = build_tiny()
    batch = make_batch()
    images = torch.randint(0, 256, (2, 2, 3, 40, 72), dtype=torch.uint8)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        vl = model.encode(images, batch.instructions)
        loss = model.action_loss(vl, batch.state, batch.actions, batch.action_is_pad, batch.embodiment_id)
        actions = model.sample_actions(vl, batch.state, batch.embodiment_id, 7)
    assert torch.isfinite(loss) and actions.dtype == torch.float32 and torch.isfinite(actions).all()


def test_n15_on_the_meta_device_has_the_official_size_and_shapes():
    with torch.device("meta"):
        model = Gr00tN15Config(size="n1.5").build()
    total = model.num_parameters()
    # 2,398,284,528 parameters: SigLIP 412.4M, mlp1 2.4M, Qwen3 (12 layers + 311M embedding) 914.7M,
    # action head 1068.8M. The official checkpoint also stores modules GR00T never runs (the untied lm_head,
    # 311M, and the SigLIP pooling head, 15M), which we do not build.
    assert 2.3e9 < total < 2.5e9, total
    assert total == 2_398_284_528
    shapes = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    prefix = "backbone.eagle_model."
    assert shapes[prefix + "language_model.model.embed_tokens.weight"] == (151_680, 2048)
    assert prefix + "language_model.model.layers.11.mlp.down_proj.weight" in shapes
    assert not any(k.startswith(prefix + "language_model.model.layers.12.") for k in shapes)
    assert shapes[prefix + "mlp1.0.weight"] == (2048, 1152)
    assert shapes[prefix + "vision_model.vision_model.embeddings.position_embedding.weight"] == (256, 1152)
    assert shapes[prefix + "vision_model.vision_model.encoder.layers.26.mlp.fc1.weight"] == (4304, 1152)
    head = "action_head."
    assert shapes[head + "model.transformer_blocks.0.attn1.to_k.weight"] == (1536, 2048)  # cross
    assert shapes[head + "model.transformer_blocks.1.attn1.to_k.weight"] == (1536, 1536)  # self
    assert shapes[head + "model.transformer_blocks.15.norm1.linear.weight"] == (3072, 1536)
    assert shapes[head + "model.transformer_blocks.15.ff.net.0.proj.weight"] == (6144, 1536)
    assert shapes[head + "model.timestep_encoder.timestep_embedder.linear_1.weight"] == (1536, 256)
    assert shapes[head + "model.proj_out_1.weight"] == (3072, 1536)
    assert shapes[head + "model.proj_out_2.weight"] == (1024, 1536)
    assert shapes[head + "state_encoder.layer1.W"] == (32, 64, 1024)
    assert shapes[head + "state_encoder.layer2.W"] == (32, 1024, 1536)
    assert shapes[head + "action_encoder.W1.W"] == (32, 32, 1536)
    assert shapes[head + "action_encoder.W2.W"] == (32, 3072, 1536)
    assert shapes[head + "action_encoder.W3.b"] == (32, 1536)
    assert shapes[head + "action_decoder.layer2.W"] == (32, 1024, 32)
    assert shapes[head + "future_tokens.weight"] == (32, 1536)
    assert shapes[head + "position_embedding.weight"] == (1024, 1536)
    assert shapes[head + "vlln.weight"] == (2048,)
    assert shapes[head + "vl_self_attention.transformer_blocks.3.attn1.to_q.weight"] == (2048, 2048)
    assert shapes[head + "vl_self_attention.transformer_blocks.3.norm3.weight"] == (2048,)
    assert not any("norm3" in k and "model.transformer_blocks" in k for k in shapes)  # DiT norms: no affine
    assert model.action_head.model.transformer_blocks[0].ff.net[1].p == 0.2


# --------------------------------------------------------------------------------------------------------
# Pieces
# --------------------------------------------------------------------------------------------------------


def test_pixel_shuffle_merges_2x2_patches_in_the_official_channel_order():
    x = torch.randn(2, 4, 6, 3)  # (N, h, w, C)
    out = pixel_shuffle(x, 0.5)
    assert out.shape == (2, 2, 3, 12)
    for i in range(2):
        for j in range(3):
            expected = torch.cat(
                [
                    x[:, 2 * i, 2 * j],
                    x[:, 2 * i, 2 * j + 1],
                    x[:, 2 * i + 1, 2 * j],
                    x[:, 2 * i + 1, 2 * j + 1],
                ],
                -1,
            )
            torch.testing.assert_close(out[:, i, j], expected, rtol=0, atol=0)


def test_prompt_layout_and_left_padding():
    tokenizer = build_offline_tokenizer()
    prompt = PromptBuilder(tokenizer)(["go", "a longer one"], num_views=2, tokens_per_image=3)
    image_id = tokenizer.convert_tokens_to_ids(IMAGE_CONTEXT)
    row = prompt.input_ids[1].tolist()
    text = tokenizer.decode(row).replace(IMAGE_CONTEXT, "#")
    assert text == (
        "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n"
        "<|im_start|>user\n<image 1><img>###</img><image 2><img>###</img>"
        "['a longer one']<|im_end|>\n<|im_start|>assistant\n"
    )
    pad = (~prompt.attention_mask[0]).sum().item()
    assert pad == len("a longer one") - len("go") and not prompt.attention_mask[0, pad:].logical_not().any()
    assert (prompt.input_ids[0, :pad] == tokenizer.pad_token_id).all()
    assert prompt.image_positions.sum(1).tolist() == [6, 6]
    assert (prompt.input_ids[prompt.image_positions] == image_id).all()
    views = prompt.view_index[1][prompt.image_positions[1]].tolist()
    assert views == [0, 0, 0, 1, 1, 1]
    # An instruction spelling the placeholder does not create image slots.
    odd = PromptBuilder(tokenizer)([f"look {IMAGE_CONTEXT}"], num_views=1, tokens_per_image=3)
    assert odd.image_positions.sum() == 3


def test_timestep_features_follow_the_official_formulas():
    t = torch.tensor([0, 500])
    features = timestep_embedding(t, 256)  # diffusers Timesteps(256, flip_sin_to_cos=True, shift=1)
    assert torch.equal(features[0], torch.cat([torch.ones(128), torch.zeros(128)]))  # [cos, sin]
    torch.testing.assert_close(features[1, 127], torch.tensor(math.cos(500 * 1e-4)))  # exp(-ln 1e4 * 127/127)
    torch.testing.assert_close(features[1, 128], torch.tensor(math.sin(500.0)))
    enc = sinusoidal_encoding(torch.tensor([[0.0, 250.0]]), 8)  # action encoder: [sin, cos], freq /half
    assert torch.equal(enc[0, 0], torch.tensor([0.0] * 4 + [1.0] * 4))
    torch.testing.assert_close(enc[0, 1, 1], torch.tensor(math.sin(250 * math.exp(-math.log(1e4) / 4))))


def test_gr00t_offers_the_backbone_protocol_methods_use() -> None:
    from framework.core import Backbone

    model = Gr00tN15Config(size="tiny", action_horizon=8).build()
    assert isinstance(model, Backbone)
    assert model.action_horizon == 8 and model.hidden_size == model.dims.llm_hidden
    tower = model.vision_tower()
    assert tower is model.backbone.eagle_model.vision_model  # shared, not a copy
    pixels = torch.zeros(1, 3, model.image_size, model.image_size)
    assert tower(pixel_values=pixels).last_hidden_state.shape[-1] == tower.config.hidden_size


def test_a_chunk_projects_the_vl_tokens_once_and_equals_the_step_by_step_integration(build_tiny, make_batch):
    """``sample`` shares the cross-attention keys/values over its Euler steps; the actions are those of
    a plain Euler loop over ``velocity`` (which projects the VL tokens every step), bit for bit."""
    from backbones.gr00t_n15.action_head import NUM_TIMESTEP_BUCKETS

    model = build_tiny()
    batch = make_batch()
    head = model.action_head
    steps, horizon = 4, model.config.action_horizon
    with torch.no_grad():
        vl = model.encode(batch.images, batch.instructions)
        state = model._pad_state(batch.state)
        embodiment = batch.embodiment_id.long()
        calls: list[int] = []
        cross = [b.attn1 for b in head.model.transformer_blocks if b.attn1.is_cross_attention]
        handles = [a.to_k.register_forward_hook(lambda *_: calls.append(1)) for a in cross]
        shared = head.sample(vl.tokens, vl.mask, state, embodiment, horizon, steps, noise=batch.noise)
        assert len(calls) == len(cross)  # once per block for the whole chunk, not once per step
        for handle in handles:
            handle.remove()

        tokens, key_mask = head.process_vl(vl.tokens, vl.mask)
        state_features = head.state_encoder(state, embodiment)
        actions = batch.noise.clone()
        for k in range(steps):
            timestep = torch.full((2,), int(k / steps * NUM_TIMESTEP_BUCKETS), dtype=torch.long)
            velocity = head.velocity(tokens, key_mask, state_features, actions, timestep, embodiment)
            actions = actions + velocity / steps
    assert len(cross) >= 1
    assert torch.equal(shared, actions)
