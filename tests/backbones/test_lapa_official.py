"""Official LAPA LAQ checkpoints: key map coverage, synthetic official-layout round trip, report, errors."""

from __future__ import annotations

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
    official_unmapped_shapes,
    to_official_state_dict,
)
from framework.errors import InvalidInputError

# our tensors with no official counterpart (different blocks, see backbones/lapa/README.md)
UNFILLED_PREFIXES = ("pos_bias.mlp.",)
UNFILLED_SUFFIXES = (".mlp.1.weight", ".mlp.1.bias", ".mlp.3.weight", ".mlp.3.bias")


def tiny(seed: int) -> LatentActionQuantizer:
    torch.manual_seed(seed)
    return LAQConfig(size="tiny").build()


def _unfilled(key: str) -> bool:
    return key.startswith(UNFILLED_PREFIXES) or key.endswith(UNFILLED_SUFFIXES)


@pytest.mark.parametrize("size", ["tiny", "full"])
def test_key_map_covers_every_other_tensor_with_matching_shapes(size: str) -> None:
    dims = LAQ_PRESETS[size]
    key_map = official_key_map(dims)
    assert len(set(key_map.values())) == len(key_map)
    with torch.device("meta"):
        model = LatentActionQuantizer(dims)
    own = model.state_dict()
    assert set(key_map.values()) == {k for k in own if not _unfilled(k)}
    assert not set(key_map) & set(official_unmapped_shapes(dims))
    assert not set(key_map) & set(official_ignored_shapes(dims))


@pytest.mark.parametrize("suffix", [".pt", ".safetensors"])
def test_synthetic_official_checkpoint_loads_with_a_report_of_the_documented_gaps(tmp_path, suffix) -> None:
    source, target = tiny(1), tiny(2)
    official = to_official_state_dict(source)
    assert is_official_state_dict(official)
    path = tmp_path / f"laq{suffix}"
    if suffix == ".pt":
        torch.save({f"module.{k}": v for k, v in official.items()}, path)  # accelerate's prefix
    else:
        save_file({k: v.contiguous() for k, v in official.items()}, str(path))
    before = {k: v.clone() for k, v in target.state_dict().items()}
    report = target.load(path, strict=False)

    dims = source.dims
    assert report.loaded == len(official_key_map(dims))
    assert report.mismatched == []
    assert report.unexpected == sorted(official_unmapped_shapes(dims))
    assert report.ignored == sorted(official_ignored_shapes(dims))
    assert report.missing == sorted(k for k in target.state_dict() if _unfilled(k))
    src, tgt = source.state_dict(), target.state_dict()
    for key in tgt:
        assert torch.equal(tgt[key], before[key] if _unfilled(key) else src[key]), key


def test_strict_load_of_a_partial_official_checkpoint_raises(tmp_path) -> None:
    path = tmp_path / "laq.pt"
    torch.save(to_official_state_dict(tiny(1)), path)
    with pytest.raises(InvalidInputError, match="maps only partly"):
        tiny(2).load(path)
    with pytest.raises(InvalidInputError, match="maps only partly"):
        LAQConfig(size="tiny", pretrained=str(path)).build()


def test_mapped_only_checkpoint_is_clean_apart_from_our_unfilled_tensors(tmp_path) -> None:
    source = tiny(1)
    own = source.state_dict()
    state = {off: own[ours] for off, ours in official_key_map(source.dims).items()}
    ours, report = convert_official_state_dict(state, tiny(2))
    assert report.unexpected == report.ignored == report.mismatched == []
    assert all(torch.equal(ours[k], own[k]) for k in ours)
    assert report.missing and all(_unfilled(k) for k in report.missing)


def test_mis_shaped_official_tensor_is_reported_and_skipped() -> None:
    source, target = tiny(1), tiny(2)
    official = to_official_state_dict(source)
    official["vq.codebooks"] = torch.zeros(3, 5)
    ours, report = convert_official_state_dict(official, target)
    assert "vq.codebook" not in ours and "vq.codebook" in report.missing
    assert report.mismatched == ["vq.codebooks: (3, 5) vs (8, 16)"]


def test_non_official_files_are_rejected(tmp_path) -> None:
    foreign = tmp_path / "other.pt"
    torch.save({"encoder.weight": torch.zeros(2)}, foreign)
    with pytest.raises(InvalidInputError, match="not an official LAPA LAQ"):
        tiny(0).load(foreign, strict=False)
    with pytest.raises(InvalidInputError, match="not found"):
        tiny(0).load(tmp_path / "missing.pt")
