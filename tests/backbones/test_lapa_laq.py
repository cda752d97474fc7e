"""LAPA LAQ re-implementation (backbones/lapa): shapes, codes, NSVQ, frozen mode, training, weights."""

from __future__ import annotations

import pytest
import torch
from pydantic import ValidationError

from backbones.lapa import LAQ_PRESETS, LAQConfig, LAQDims
from backbones.lapa.laq import NSVQ, LatentActionQuantizer
from backbones.lapa.train import replace_codes_now, train_laq
from framework.core.errors import InvalidInputError

MOVES = torch.tensor([[0, 4], [4, 0], [0, -4], [-4, 0]])


def moving_squares(n: int, seed: int, size: int = 32, sq: int = 8) -> tuple[torch.Tensor, torch.Tensor]:
    """Pairs of uint8 frames: a gradient background and a colored square that moves 4 px in one of 4 ways."""
    gen = torch.Generator().manual_seed(seed)
    first = torch.zeros(n, 3, size, size, dtype=torch.uint8)
    nxt = first.clone()
    ramp = torch.linspace(0, 60, size)[None, None, :]
    for i in range(n):
        background = (torch.rand(3, 1, 1, generator=gen) * 60 + ramp).expand(3, size, size).to(torch.uint8)
        y, x = torch.randint(4, size - sq - 4, (2,), generator=gen).tolist()
        color = torch.randint(80, 256, (3, 1, 1), generator=gen).to(torch.uint8)
        dy, dx = MOVES[torch.randint(0, 4, (1,), generator=gen)].flatten().tolist()
        first[i], nxt[i] = background, background
        first[i, :, y : y + sq, x : x + sq] = color
        nxt[i, :, y + dy : y + dy + sq, x + dx : x + dx + sq] = color
    return first, nxt


def tiny(seed: int = 0, **fields: object) -> LatentActionQuantizer:
    torch.manual_seed(seed)
    return LAQConfig(size="tiny", **fields).build()


def test_presets_match_the_official_laq_and_reject_bad_dims() -> None:
    full = LAQ_PRESETS["full"]
    assert (full.image_size, full.patch_size, full.dim, full.quant_dim) == (256, 32, 1024, 32)
    assert (full.codebook_size, full.code_seq_len, full.spatial_depth, full.temporal_depth) == (8, 4, 8, 8)
    assert (full.heads, full.dim_head, full.grid, full.code_side) == (16, 64, 8, 2)
    good = LAQ_PRESETS["tiny"].model_dump()
    for bad in ({"code_seq_len": 3}, {"patch_size": 5}, {"patch_size": 16}):
        with pytest.raises(ValidationError):
            LAQDims(**{**good, **bad})
    with pytest.raises(ValidationError):
        LAQConfig(size="huge")


def test_encode_forward_decode_shapes_and_code_range() -> None:
    model = tiny().eval()
    a, b = moving_squares(3, seed=1, size=40)  # not the model's 32: resized inside
    codes, latents = model.encode(a, b)
    assert codes.shape == (3, 4) and codes.dtype == torch.long
    assert latents.shape == (3, 4, 16) and latents.dtype == torch.float32
    assert int(codes.min()) >= 0 and int(codes.max()) < model.codebook_size
    torch.testing.assert_close(latents, model.vq.codebook[codes])
    out = model(a, b)
    assert out.recon.shape == (3, 3, 32, 32) and out.loss.ndim == 0 and out.loss.item() > 0
    assert torch.equal(out.codes, codes)
    assert 1.0 <= out.perplexity.item() <= model.codebook_size
    torch.testing.assert_close(model.decode(a, codes), out.recon)  # eval forward = hard codes
    assert model.latent_delta(a, b).shape == (3, 4, 16)
    with pytest.raises(InvalidInputError, match="uint8"):
        model.encode(a.float(), b)


def test_encoder_attends_over_time_without_a_causal_mask() -> None:
    model = tiny().eval()
    a, b = moving_squares(2, seed=7)
    x_t, x_next = model.preprocess(a), model.preprocess(b)
    with torch.no_grad():
        emb, first, last = model._embed_and_encode(x_t, x_next)
        emb2, first2, last2 = model._embed_and_encode(x_t, model.preprocess(b.flip(-1)))
    assert torch.equal(emb, emb2)  # the decoder's queries: the first frame's patch embeddings only
    assert not torch.allclose(first, first2)  # first-frame tokens see the next frame (official: no mask)
    assert not torch.allclose(last, last2)


def test_codes_cover_the_codebook_when_it_is_spread() -> None:
    model = tiny()
    with torch.no_grad():  # place codes so that different deltas land on different entries
        model.vq.codebook.mul_(1e-3)
    a, b = moving_squares(16, seed=2)
    codes, _ = model.eval().encode(a, b)
    assert int(codes.max()) < 8 and codes.unique().numel() >= 2


def test_encode_is_deterministic_in_eval_and_training_forward_adds_noise() -> None:
    model = tiny()
    a, b = moving_squares(4, seed=3)
    model.eval()
    c1, l1 = model.encode(a, b)
    c2, l2 = model.encode(a, b)
    assert torch.equal(c1, c2) and torch.equal(l1, l2)
    assert torch.equal(model(a, b).recon, model(a, b).recon)
    model.train()
    r1, r2 = model(a, b), model(a, b)
    assert torch.equal(r1.codes, r2.codes)
    assert not torch.allclose(r1.recon, r2.recon)  # NSVQ noise substitution


def test_nsvq_noise_has_the_quantization_error_norm_and_passes_gradients() -> None:
    dims = LAQDims(**{**LAQ_PRESETS["tiny"].model_dump(), "dim": 16})
    vq = NSVQ(dims)
    with torch.no_grad():
        vq.project_out.weight.copy_(torch.eye(16))
        vq.project_out.bias.zero_()
    z = torch.randn(5, 4, 16, requires_grad=True)
    out, codes, _, _ = vq(z, noise=True)
    hard = vq.codebook[codes]
    # the official decode views the (B*L, D) vectors as (B, D, L) and transposes: undo that view
    quantized = out.transpose(1, 2).reshape(5, 4, 16)
    torch.testing.assert_close((quantized - z).norm(dim=-1), (z - hard).norm(dim=-1), rtol=1e-4, atol=1e-5)
    out.sum().backward()
    assert z.grad is not None and z.grad.abs().sum() > 0
    assert vq.codebook.grad is not None and vq.codebook.grad[codes.unique()].abs().sum() > 0
    hard_out, hard_codes, _, _ = vq(z.detach(), noise=False)
    assert torch.equal(hard_codes, codes)
    torch.testing.assert_close(hard_out, vq.decode(hard))
    torch.testing.assert_close(hard_out, hard.reshape(5, 16, 4).transpose(1, 2))
    assert not torch.allclose(hard_out, hard)  # not a plain transpose-free layout for L > 1
    assert int(vq.code_usage.sum()) == codes.numel()  # counted in training only


def test_replace_unused_codes_copies_used_entries_and_resets_counts() -> None:
    vq = NSVQ(LAQ_PRESETS["tiny"])
    vq.code_usage.copy_(torch.tensor([50, 0, 0, 40, 0, 0, 0, 0]))
    before = vq.codebook.detach().clone()
    assert vq.replace_unused_codes(num_batches=100) == 6
    after = vq.codebook.detach()
    torch.testing.assert_close(after[[0, 3]], before[[0, 3]])
    for i in (1, 2, 4, 5, 6, 7):
        nearest = torch.cdist(after[i : i + 1], before[[0, 3]]).min()
        assert nearest < 1e-6
    assert int(vq.code_usage.sum()) == 0
    schedule = [s for s in range(0, 6000) if replace_codes_now(s)]
    assert schedule[:11] == [10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 200]
    assert schedule[-3:] == [3500, 4000, 4500] and len(schedule) == 9 + 9 + 8


def test_frozen_has_no_grads_and_stays_in_eval() -> None:
    model = tiny(frozen=True)
    assert not any(p.requires_grad for p in model.parameters())
    model.train()
    assert not model.training and not any(m.training for m in model.modules())
    a, b = moving_squares(2, seed=4)
    out = model(a, b)
    assert out.loss.grad_fn is None and out.recon.grad_fn is None
    _, latents = model.encode(a, b)
    assert latents.grad_fn is None
    with pytest.raises(InvalidInputError, match="frozen"):
        train_laq(model, [(a, b)], steps=1)
    trainable = tiny()
    trainable.train()
    assert trainable.training and trainable(a, b).loss.grad_fn is not None


@pytest.mark.slow  # 150 LAQ training steps: ~70 s on 2 cores
def test_reconstruction_loss_falls_in_a_short_training() -> None:
    torch.manual_seed(0)
    first, nxt = moving_squares(64, seed=0)
    batches = [(first[i : i + 16], nxt[i : i + 16]) for i in range(0, 64, 16)]
    model = tiny()
    steps: list[int] = []
    log = train_laq(model, batches, steps=150, lr=2e-3, on_step=lambda s, _: steps.append(s))
    assert steps == list(range(1, 151)) and len(log.recon_loss) == 150
    start = sum(log.recon_loss[:4]) / 4
    end = sum(log.recon_loss[-8:]) / 8
    assert end <= start / 2, (start, end)
    assert [step for step, _ in log.replaced] == list(range(11, 102, 10))  # 0-based 10, 20, ..., 100
    model.eval()
    with torch.no_grad():
        loss = model(first, nxt).recon_loss.item()
    black = (nxt.float() / 255).pow(2).mean().item()
    assert loss < black / 2, (loss, black)  # it reconstructs the scene, not just a constant


def test_safetensors_round_trip(tmp_path) -> None:
    model = tiny(seed=5)
    path = tmp_path / "laq.safetensors"
    model.save(path, size="tiny")
    loaded = LAQConfig(size="tiny", pretrained=str(path), frozen=True).build()
    for key, value in model.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key]), key
    a, b = moving_squares(3, seed=6)
    model.eval()
    assert torch.equal(model.encode(a, b)[0], loaded.encode(a, b)[0])
    torch.testing.assert_close(model(a, b).recon, loaded(a, b).recon)
    assert not tiny(seed=6).state_dict()["vq.codebook"].equal(loaded.state_dict()["vq.codebook"])
    with pytest.raises(InvalidInputError, match="not found"):
        LAQConfig(size="tiny", pretrained=str(tmp_path / "missing.safetensors")).build()
    with pytest.raises(InvalidInputError, match="expected 'full'"):
        LatentActionQuantizer(LAQ_PRESETS["tiny"]).load(path, expected_size="full")
    other = LAQDims(**{**LAQ_PRESETS["tiny"].model_dump(), "quant_dim": 8})
    with pytest.raises(InvalidInputError, match="mis-shaped"):
        LatentActionQuantizer(other).load(path)
