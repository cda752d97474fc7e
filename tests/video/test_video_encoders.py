"""Demo-video encoders: shapes, SigLIP copy vs sharing, frozen behaviour, cache keys, pretrained loading."""

from __future__ import annotations

import pytest
import torch
from torch import nn
from transformers import VJEPA2Config, VJEPA2Model

from backbones.gr00t_n15.config import Gr00tN15Config
from backbones.gr00t_n15.vlm import preprocess_images
from backbones.video.config import VideoEncoderConfig
from backbones.video.encoders import VJEPA2_PRESETS, build_demo_encoder
from backbones.video.preprocess import preprocess_vjepa2
from framework.core.errors import InvalidInputError

TINY = VideoEncoderConfig(size="tiny", num_frames=8)


def _frames(b: int, t: int, h: int = 40, w: int = 52, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (b, t, 3, h, w), dtype=torch.uint8, generator=g)


@pytest.fixture(scope="module")
def backbone():
    torch.manual_seed(0)
    return Gr00tN15Config(size="tiny").build()


def test_tiny_vjepa2_shapes():
    enc = build_demo_encoder(TINY)
    assert (enc.num_frames, enc.image_size, enc.out_dim) == (8, 32, 64)
    assert enc.num_tokens == (8 // 2) * (32 // 16) ** 2 == 16
    out = enc(_frames(2, 8))
    assert out.shape == (2, 16, 64) and out.dtype == torch.float32 and torch.isfinite(out).all()
    assert enc.model.predictor is None  # encoder only
    one = enc(_frames(2, 8)[:1])
    torch.testing.assert_close(one, out[:1], atol=1e-5, rtol=1e-5)  # samples are independent


def test_vjepa2_matches_hf_model_on_preprocessed_pixels():
    enc = build_demo_encoder(TINY)
    frames = _frames(1, 8, 70, 90)
    ref = enc.model(pixel_values_videos=preprocess_vjepa2(frames, 32), skip_predictor=True).last_hidden_state
    torch.testing.assert_close(enc(frames), ref)


def test_vitl_on_meta_gives_8192_tokens_of_1024():
    with torch.device("meta"):
        enc = build_demo_encoder(VideoEncoderConfig())
        out = enc(torch.empty(1, 64, 3, 256, 256, dtype=torch.uint8))
    assert (enc.num_tokens, enc.out_dim, enc.image_size) == (8192, 1024, 256)
    assert out.shape == (1, 8192, 1024)
    assert sum(p.numel() for p in enc.parameters()) == 303_885_312  # ViT-L encoder, no predictor
    cfg = enc.model.config
    dims = (cfg.num_hidden_layers, cfg.num_attention_heads, cfg.patch_size, cfg.tubelet_size)
    assert dims == (24, 16, 16, 2)


def test_small_preset_token_count():
    cfg = VideoEncoderConfig(size="small", num_frames=16)
    enc = build_demo_encoder(cfg)
    assert (enc.num_tokens, enc.out_dim) == (8 * 16, 192)
    assert enc(_frames(1, 16)).shape == (1, 128, 192)


def test_siglip_frame_major_tokens_from_a_frozen_copy(backbone):
    enc = build_demo_encoder(VideoEncoderConfig(kind="siglip", num_frames=3), backbone)
    tower = backbone.backbone.eagle_model.vision_model
    patches = (backbone.image_size // tower.config.patch_size) ** 2
    assert (enc.image_size, enc.out_dim, enc.num_tokens) == (backbone.image_size, 32, 3 * patches)
    frames = _frames(2, 3, 64, 64)
    out = enc(frames)
    assert out.shape == (2, 3 * patches, 32)
    for t in range(3):
        pixels = preprocess_images(frames[:, t], backbone.image_size, torch.float32)
        ref = tower(pixel_values=pixels).last_hidden_state
        torch.testing.assert_close(out[:, t * patches : (t + 1) * patches], ref)
    assert enc.tower is not tower
    assert all(not p.requires_grad for p in enc.parameters())
    assert all(p.requires_grad for p in tower.parameters())  # tune_visual=True: the backbone still trains
    key = enc.cache_key()
    saved = {k: v.clone() for k, v in tower.state_dict().items()}
    with torch.no_grad():
        for p in tower.parameters():
            p.add_(1.0)
    try:
        torch.testing.assert_close(enc(frames), out)  # the copy did not move
        assert enc.cache_key() == key
    finally:
        tower.load_state_dict(saved)


def test_siglip_trainable_shares_the_backbone_tower(backbone):
    enc = build_demo_encoder(VideoEncoderConfig(kind="siglip", num_frames=2, frozen=False), backbone)
    tower = backbone.backbone.eagle_model.vision_model
    assert enc.encoder_module() is tower
    assert len(list(enc.parameters())) == 0 and len(enc.state_dict()) == 0  # not duplicated in checkpoints
    enc(_frames(1, 2, 56, 56)).sum().backward()
    assert tower.vision_model.embeddings.patch_embedding.weight.grad is not None
    backbone.zero_grad()
    with pytest.raises(InvalidInputError, match="cannot be cached"):
        enc.cache_key()


def test_frozen_no_grads_and_eval_kept():
    enc = build_demo_encoder(TINY)
    parent = nn.ModuleDict({"enc": enc, "head": nn.Linear(2, 2)})
    parent.train()
    assert parent["head"].training
    assert not any(m.training for m in enc.modules())
    assert all(not p.requires_grad for p in enc.parameters())
    out = enc(_frames(1, 8))
    assert not out.requires_grad


def test_trainable_vjepa2_trains():
    enc = build_demo_encoder(VideoEncoderConfig(size="tiny", num_frames=8, frozen=False))
    enc.train()
    assert enc.training and enc.model.training
    enc(_frames(1, 8)).pow(2).mean().backward()
    assert enc.model.encoder.embeddings.patch_embeddings.proj.weight.grad is not None
    with pytest.raises(InvalidInputError):
        enc.cache_key()


def test_output_independent_of_caller_autocast():
    enc = build_demo_encoder(TINY)
    frames = _frames(1, 8)
    ref = enc(frames)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = enc(frames)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, ref, atol=0, rtol=0)


def test_cache_key_changes_with_every_config_field(backbone):
    base = build_demo_encoder(TINY).cache_key()
    assert len(base) == 64 and base == build_demo_encoder(TINY).cache_key()  # deterministic init
    variants = [
        TINY.model_copy(update={"num_frames": 10}),
        TINY.model_copy(update={"image_size": 48}),
        TINY.model_copy(update={"size": "small"}),
        TINY.model_copy(update={"kind": "siglip"}),
        TINY.model_copy(update={"kind": "siglip", "image_size": 28}),
    ]
    keys = [build_demo_encoder(v, backbone).cache_key() for v in variants]
    assert len({base, *keys}) == len(variants) + 1


def test_cache_key_changes_with_the_weights_and_dtype():
    enc = build_demo_encoder(TINY)
    key = enc.cache_key()
    state = {k: v.clone() for k, v in enc.state_dict().items()}
    state["model.encoder.layernorm.bias"] += 1e-3
    enc.load_state_dict(state)
    perturbed = enc.cache_key()
    assert perturbed != key
    other = build_demo_encoder(TINY)
    with torch.no_grad():  # in-place edits before the first cache_key call are seen too
        other.model.encoder.layer[0].mlp.fc1.weight[0, 0] += 1.0
    assert other.cache_key() not in (key, perturbed)
    assert build_demo_encoder(TINY).to(torch.float64).cache_key() != key
    parent = nn.ModuleDict({"enc": build_demo_encoder(TINY)})
    assert parent["enc"].cache_key() == key
    parent.load_state_dict({f"enc.{k}": v for k, v in state.items()})  # e.g. a policy checkpoint restore
    assert parent["enc"].cache_key() == perturbed


def test_pretrained_round_trip(tmp_path):
    torch.manual_seed(123)
    model = VJEPA2Model(VJEPA2Config(**VJEPA2_PRESETS["tiny"], frames_per_clip=8))
    model.save_pretrained(tmp_path / "ckpt")
    enc = build_demo_encoder(TINY.model_copy(update={"pretrained": str(tmp_path / "ckpt")}))
    frames = _frames(1, 8)
    ref = model(pixel_values_videos=preprocess_vjepa2(frames, 32), skip_predictor=True).last_hidden_state
    torch.testing.assert_close(enc(frames), ref)
    assert enc.cache_key() != build_demo_encoder(TINY).cache_key()


def test_pretrained_missing_files_name_the_dir(tmp_path):
    with pytest.raises(InvalidInputError, match=str(tmp_path / "nope")):
        build_demo_encoder(TINY.model_copy(update={"pretrained": str(tmp_path / "nope")}))
    VJEPA2Config(**VJEPA2_PRESETS["tiny"]).save_pretrained(tmp_path / "cfg_only")  # config.json, no weights
    with pytest.raises(InvalidInputError, match="cfg_only"):
        build_demo_encoder(TINY.model_copy(update={"pretrained": str(tmp_path / "cfg_only")}))


def test_invalid_configs_and_inputs(backbone):
    with pytest.raises(InvalidInputError, match="tubelet"):
        build_demo_encoder(TINY.model_copy(update={"num_frames": 7}))
    with pytest.raises(InvalidInputError, match="patch_size"):
        build_demo_encoder(TINY.model_copy(update={"image_size": 40}))
    with pytest.raises(InvalidInputError, match="backbone"):
        build_demo_encoder(TINY.model_copy(update={"kind": "siglip"}))
    with pytest.raises(InvalidInputError, match="pretrained"):
        build_demo_encoder(TINY.model_copy(update={"kind": "siglip", "pretrained": "x"}), backbone)
    enc = build_demo_encoder(TINY)
    with pytest.raises(ValueError, match="T=8"):
        enc(_frames(1, 6))
    with pytest.raises(ValueError, match="uint8"):
        enc(_frames(1, 8).float())
