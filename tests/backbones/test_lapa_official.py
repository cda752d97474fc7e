"""Official LAPA LAQ checkpoints: full key map coverage, strict synthetic official-layout round trip, errors.

Numerical parity with the official module itself is in ``test_lapa_parity.py`` (needs the official source).
"""

from __future__ import annotations

import re

import pytest
import torch
from safetensors.torch import save_file

from backbones.lapa import LAQ_PRESETS, LAQConfig
from backbones.lapa.laq import LatentActionQuantizer
from backbones.lapa.official import (
    convert_official_state_dict,
    is_official_state_dict,
    official_ignored_shapes,
    official_key_map,
    to_official_state_dict,
)
from framework.core.errors import InvalidInputError

# official tensors per preset: (mapped, ignored); the official LatentActionQuantization of `full` has 493
COVERAGE = {"tiny": (78, 9), "full": (421, 72)}


def tiny(seed: int) -> LatentActionQuantizer:
    torch.manual_seed(seed)
    return LAQConfig(size="tiny").build()


@pytest.mark.parametrize("size", ["tiny", "full"])
def test_key_map_fills_every_tensor_of_ours_with_matching_shapes(size: str) -> None:
    dims = LAQ_PRESETS[size]
    key_map, ignored = official_key_map(dims), official_ignored_shapes(dims)
    assert len(set(key_map.values())) == len(key_map)
    with torch.device("meta"):
        model = LatentActionQuantizer(dims)
    own = model.state_dict()
    assert set(key_map.values()) == set(own)  # none of ours left unfilled
    assert not set(key_map) & set(ignored)
    assert (len(key_map), len(ignored)) == COVERAGE[size]
    # the only ignored tensors: the self-attention's unused context norm and its empty null key/values
    unused = re.compile(r"\w+_transformer\.layers\.\d+\.1\.(context_norm\.(gamma|beta)|null_kv)")
    assert all(unused.fullmatch(k) for k in ignored)
    assert all(
        shape == (dims.heads, 0, dims.dim_head) for k, shape in ignored.items() if k.endswith("null_kv")
    )
    assert own["enc_spatial.blocks.0.ff.proj_in.weight"].shape == (2 * dims.ff_inner, dims.dim)
    assert own["dec_spatial.blocks.0.cross.null_kv"].shape == (dims.heads, 4, dims.dim_head)
    assert own["pos_bias.mlp.2.weight"].shape == (dims.dim, dims.dim)
    if size == "full":
        assert dims.ff_inner == 2730  # int(4 * 2/3 * 1024)


@pytest.mark.parametrize("suffix", [".pt", ".safetensors"])
def test_synthetic_official_checkpoint_loads_strictly_and_fully(tmp_path, suffix) -> None:
    source, target = tiny(1), tiny(2)
    official = to_official_state_dict(source)
    assert is_official_state_dict(official)
    path = tmp_path / f"laq{suffix}"
    if suffix == ".pt":
        torch.save({f"module.{k}": v for k, v in official.items()}, path)  # accelerate's prefix
    else:
        save_file({k: v.contiguous() for k, v in official.items()}, str(path))
    report = target.load(path)  # strict

    dims = source.dims
    assert report.ok
    assert report.loaded == len(official_key_map(dims)) == len(target.state_dict())
    assert report.missing == report.unexpected == report.mismatched == []
    assert report.ignored == sorted(official_ignored_shapes(dims))
    src, tgt = source.state_dict(), target.state_dict()
    for key in tgt:
        assert torch.equal(tgt[key], src[key]), key
    a = torch.randint(0, 256, (2, 3, 32, 32), dtype=torch.uint8)
    b = a.roll(4, dims=3)
    source.eval()
    target.eval()
    assert torch.equal(source.encode(a, b)[0], target.encode(a, b)[0])
    assert torch.equal(source(a, b).recon, target(a, b).recon)


def test_laq_config_pretrained_accepts_an_official_checkpoint(tmp_path) -> None:
    source = tiny(1)
    path = tmp_path / "laq_openx.pt"
    torch.save(to_official_state_dict(source), path)
    loaded = LAQConfig(size="tiny", pretrained=str(path), frozen=True).build()
    for key, value in source.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key]), key


def test_strict_load_of_an_incomplete_official_checkpoint_names_file_and_keys(tmp_path) -> None:
    official = to_official_state_dict(tiny(1))
    del official["dec_spatial_transformer.layers.0.2.null_kv"]
    official["enc_spatial_transformer.layers.0.1.extra"] = torch.zeros(3)
    path = tmp_path / "laq.pt"
    torch.save(official, path)
    pattern = r"laq\.pt: official LAQ checkpoint maps only partly.*dec_spatial\.blocks\.0\.cross\.null_kv"
    with pytest.raises(InvalidInputError, match=pattern) as err:
        tiny(2).load(path)
    assert "enc_spatial_transformer.layers.0.1.extra" in str(err.value)
    with pytest.raises(InvalidInputError, match="maps only partly"):
        LAQConfig(size="tiny", pretrained=str(path)).build()
    report = tiny(2).load(path, strict=False)  # what maps is copied, the rest reported
    assert report.missing == ["dec_spatial.blocks.0.cross.null_kv"]
    assert report.unexpected == ["enc_spatial_transformer.layers.0.1.extra"]


def test_official_checkpoint_of_another_size_is_refused(tmp_path) -> None:
    with torch.device("meta"):
        full = LatentActionQuantizer(LAQ_PRESETS["full"])
    official = {k: torch.zeros(v.shape) for k, v in full.state_dict().items() if k.startswith("vq.")}
    official = {off: official[ours] for off, ours in official_key_map(full.dims).items() if ours in official}
    _, report = convert_official_state_dict(official, tiny(0))
    assert "vq.codebooks: (8, 32) vs (8, 16)" in report.mismatched
    assert not report.ok


def test_mis_shaped_official_tensors_are_reported_and_skipped() -> None:
    source, target = tiny(1), tiny(2)
    official = to_official_state_dict(source)
    official["vq.codebooks"] = torch.zeros(3, 5)
    official["enc_temporal_transformer.layers.0.1.null_kv"] = torch.zeros(2, 2, 32)  # would be used
    ours, report = convert_official_state_dict(official, target)
    assert "vq.codebook" not in ours and report.missing == ["vq.codebook"]
    assert report.mismatched == [
        "enc_temporal_transformer.layers.0.1.null_kv: (2, 2, 32) vs (2, 0, 32) (unused)",
        "vq.codebooks: (3, 5) vs (8, 16)",
    ]


def test_non_official_files_are_rejected(tmp_path) -> None:
    foreign = tmp_path / "other.pt"
    torch.save({"encoder.weight": torch.zeros(2)}, foreign)
    with pytest.raises(InvalidInputError, match="not an official LAPA LAQ"):
        tiny(0).load(foreign, strict=False)
    with pytest.raises(InvalidInputError, match="not found"):
        tiny(0).load(tmp_path / "missing.pt")
