"""Numerical parity of our LAQ with the official LAPA ``LatentActionQuantization`` (random weights).

Skipped unless ``DCVLA_LAPA_SRC`` points at a checkout of ``LatentActionPretraining/LAPA`` (the repo root,
its ``laq/`` or its ``laq/laq_model/``) and the official modules' pure-python deps (``einops``,
``beartype``) are importable, e.g.::

    pip install --target /tmp/lapa_deps einops beartype
    DCVLA_LAPA_SRC=/path/to/LAPA PYTHONPATH=/tmp/lapa_deps pytest -q tests/backbones/test_lapa_parity.py

Only ``attention.py``, ``nsvq.py`` and ``latent_action_quantization.py`` are imported (not the package's
``__init__``, which pulls in the trainer's deps). The official NSVQ hard-codes ``device='cuda'``; the test
builds it on the CPU instead.
"""

from __future__ import annotations

import importlib
import os
import sys
import types
from pathlib import Path

import pytest
import torch

from backbones.lapa import LAQ_PRESETS, LAQDims
from backbones.lapa.laq import LatentActionQuantizer
from backbones.lapa.official import official_ignored_shapes, official_key_map

pytestmark = pytest.mark.parity

# a small config the official NSVQ supports (code_seq_len 4 needs an 8x8 patch grid); depth 2 checks indexing
DIMS = LAQDims(
    image_size=64,
    patch_size=8,
    dim=64,
    quant_dim=16,
    codebook_size=8,
    code_seq_len=4,
    spatial_depth=2,
    temporal_depth=2,
    heads=2,
    dim_head=32,
)
ATOL = 1e-5


def _official_dir() -> Path:
    src = os.environ.get("DCVLA_LAPA_SRC")
    if not src:
        pytest.skip("DCVLA_LAPA_SRC is not set (a checkout of LatentActionPretraining/LAPA)")
    root = Path(src)
    for cand in (root, root / "laq_model", root / "laq" / "laq_model"):
        if (cand / "latent_action_quantization.py").is_file():
            return cand
    pytest.skip(f"DCVLA_LAPA_SRC={src} holds no laq_model/latent_action_quantization.py")


@pytest.fixture
def official(monkeypatch: pytest.MonkeyPatch) -> types.ModuleType:
    """The official ``latent_action_quantization`` module, with a CPU NSVQ."""
    folder = _official_dir()
    pytest.importorskip("einops")
    pytest.importorskip("beartype")
    package = types.ModuleType("laq_model")
    package.__path__ = [str(folder)]  # a bare package: skip laq_model/__init__ (trainer deps)
    for name in [m for m in sys.modules if m == "laq_model" or m.startswith("laq_model.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "laq_model", package)
    for sub in ("attention", "nsvq", "latent_action_quantization"):
        monkeypatch.setitem(sys.modules, f"laq_model.{sub}", importlib.import_module(f"laq_model.{sub}"))
    module = sys.modules["laq_model.latent_action_quantization"]
    base = sys.modules["laq_model.nsvq"].NSVQ

    class CpuNSVQ(base):  # type: ignore[misc, valid-type]
        def __init__(self, *args: object, **kwargs: object) -> None:
            kwargs["device"] = torch.device("cpu")
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(module, "NSVQ", CpuNSVQ)
    return module


def _build_official(module: types.ModuleType, dims: LAQDims) -> torch.nn.Module:
    return module.LatentActionQuantization(
        dim=dims.dim,
        quant_dim=dims.quant_dim,
        codebook_size=dims.codebook_size,
        image_size=dims.image_size,
        patch_size=dims.patch_size,
        spatial_depth=dims.spatial_depth,
        temporal_depth=dims.temporal_depth,
        dim_head=dims.dim_head,
        heads=dims.heads,
        code_seq_len=dims.code_seq_len,
    )


def _frames(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    a = torch.randint(0, 256, (n, 3, DIMS.image_size, DIMS.image_size), generator=gen, dtype=torch.uint8)
    b = a.roll(shifts=(3, -5), dims=(2, 3))  # a moved frame, plus some noise
    b = (b.int() + torch.randint(-20, 21, b.shape, generator=gen)).clamp(0, 255).to(torch.uint8)
    return a, b


def _official_delta(off: torch.nn.Module, video: torch.Tensor) -> torch.Tensor:
    """The official continuous latent action ``(B, L, quant_dim)`` (what ``NSVQ.inference`` quantizes)."""
    b = video.shape[0]
    first = off.to_patch_emb_first_frame(video[:, :, :1])
    rest = off.to_patch_emb_first_frame(video[:, :, 1:])
    f, last = off.encode(torch.cat([first, rest], dim=1))
    f, last = f.reshape(b, -1, f.shape[-1]), last.reshape(b, -1, last.shape[-1])
    return (off.vq.encode(last, b) - off.vq.encode(f, b)).reshape(b, -1, off.vq.embedding_dim)


@pytest.mark.parametrize("size", ["tiny", "full"])
def test_official_state_dict_keys_and_shapes_map_fully(official: types.ModuleType, size: str) -> None:
    dims = LAQ_PRESETS[size] if size == "full" else DIMS  # the official NSVQ cannot build our tiny grid
    with torch.device("meta"):
        off = _build_official(official, dims)
        ours = LatentActionQuantizer(dims)
    state, own = off.state_dict(), ours.state_dict()
    key_map, ignored = official_key_map(dims), official_ignored_shapes(dims)
    assert set(state) == set(key_map) | set(ignored)
    assert sorted(key_map.values()) == sorted(own)
    for key, tensor in state.items():
        want = own[key_map[key]].shape if key in key_map else ignored[key]
        assert tuple(tensor.shape) == tuple(want), key
    if size == "full":
        assert (len(state), len(key_map), len(ignored)) == (493, 421, 72)
        unused = sum(p.numel() for k, p in off.named_parameters() if k in ignored)  # context-norm gains
        assert sum(p.numel() for p in off.parameters()) == sum(p.numel() for p in ours.parameters()) + unused


def test_codes_latents_and_reconstruction_match_the_official_module(
    official: types.ModuleType, tmp_path: Path
) -> None:
    torch.manual_seed(0)
    off = _build_official(official, DIMS).eval()
    with torch.no_grad():  # move every tensor off its init (ones / zeros) so that a mix-up shows
        for tensor in off.state_dict().values():
            if tensor.is_floating_point() and tensor.numel():
                tensor.add_(0.05 * torch.randn_like(tensor))
        off.vq.codebooks.mul_(0.05)  # spread the deltas over several codes
    path = tmp_path / "laq_official.pt"
    torch.save({f"module.{k}": v for k, v in off.state_dict().items()}, path)
    ours = LatentActionQuantizer(DIMS)
    report = ours.load(path)  # strict
    assert report.ok and report.loaded == len(ours.state_dict())
    assert len(report.ignored) == len(official_ignored_shapes(DIMS))
    ours.eval()

    a, b = _frames(4, seed=1)
    video = torch.stack([a, b], dim=2).float() / 255.0  # (B, 3, 2, S, S)
    with torch.no_grad():
        off_codes = off.inference(video, return_only_codebook_ids=True)
        off_recon = off.inference(video)
        off_delta = _official_delta(off, video)
    codes, latents = ours.encode(a, b)
    delta = ours.latent_delta(a, b)
    out = ours(a, b)
    diffs = {
        "delta": (delta - off_delta).abs().max().item(),
        "latents": (latents - off.vq.codebooks[off_codes]).abs().max().item(),
        "recon": (out.recon - off_recon).abs().max().item(),
        "decode": (ours.decode(a, off_codes) - off_recon).abs().max().item(),
    }
    print("LAQ parity max abs diffs:", diffs, "codes:", codes.tolist())
    assert torch.equal(codes, off_codes)
    assert codes.unique().numel() >= 2  # the check covers more than one code
    assert all(v <= ATOL for v in diffs.values()), diffs

    # training forward (NSVQ noise): the same noise draw from the same seed gives the same loss
    off.train()
    ours.train()
    torch.manual_seed(7)
    off_loss, _ = off(video)
    torch.manual_seed(7)
    loss = ours(a, b).recon_loss.detach()
    print("LAQ parity train recon loss:", loss.item(), off_loss.item())
    assert abs(loss.item() - off_loss.item()) <= ATOL
