"""Official UniSkill ISD (``IDM``) checkpoints: key map coverage, synthetic official-layout round trip."""

from __future__ import annotations

import pytest
import torch

from backbones.uniskill.config import ISDConfig
from backbones.uniskill.isd import InverseSkillDynamics, build_isd, load_isd_weights
from backbones.uniskill.official import is_official_state_dict, official_key, to_official_state_dict
from framework.core.errors import InvalidInputError

TINY = ISDConfig(size="tiny", frozen=False)


def _perturbed(model: InverseSkillDynamics, seed: int) -> InverseSkillDynamics:
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for value in model.state_dict().values():
            if value.is_floating_point():
                value.add_(0.05 * torch.randn(value.shape, generator=gen))  # keeps BN vars > 0
    return model


def test_every_non_depth_key_has_a_distinct_official_name() -> None:
    model = InverseSkillDynamics(TINY)
    own = [k for k in model.state_dict() if not k.startswith("depth_model.")]
    names = [official_key(k) for k in own]
    assert len(set(names)) == len(names)
    assert official_key("depth_model.head.conv1.weight") is None
    assert official_key("rgb.embedder.embedder.convolution.weight") == "visual_encoder.0.weight"
    assert official_key("rgb.encoder.stages.3.layers.1.layer.1.normalization.running_var") == (
        "visual_encoder.7.1.bn2.running_var"
    )
    assert official_key("rgb.encoder.stages.1.layers.0.shortcut.convolution.weight") == (
        "visual_encoder.5.0.downsample.0.weight"
    )
    assert official_key("blocks.1.temporal_attn.in_proj_weight") == (
        "transformer.layers.1.temporal_attn.multihead_attn.in_proj_weight"
    )
    assert official_key("depth_embed.0.weight") == "depth_proj.1.weight"
    assert official_key("token_head.1.bias") == "latent_proj.bias"
    with pytest.raises(ValueError, match="no official"):
        official_key("rgb.encoder.stages.0.layers.0.layer.2.convolution.weight")


@pytest.mark.parametrize("suffix", [".pth", ".safetensors"])
def test_synthetic_official_checkpoint_loads_every_isd_tensor(tmp_path, suffix) -> None:
    source = _perturbed(InverseSkillDynamics(TINY), seed=1)
    official = to_official_state_dict(source)
    assert is_official_state_dict(official) and not any(k.startswith("depth_model.") for k in official)
    path = tmp_path / f"idm{suffix}"
    if suffix == ".pth":
        torch.save({"module." + k: v for k, v in official.items()}, path)
    else:
        from safetensors.torch import save_file

        save_file({k: v.contiguous() for k, v in official.items()}, str(path))
    target = InverseSkillDynamics(TINY)
    report = load_isd_weights(target, path)
    assert report.unexpected == [] and report.mismatched == []
    assert report.missing and all(k.startswith("depth_model.") for k in report.missing)
    assert report.loaded == len(official)
    src, tgt = source.state_dict(), target.state_dict()
    assert all(torch.equal(tgt[k], src[k]) for k in tgt if not k.startswith("depth_model."))
    depth_dir = tmp_path / "depth"
    source.depth_model.save_pretrained(depth_dir)  # the official file has no depth model: a local HF dir
    config = TINY.model_copy(update={"pretrained": str(path), "depth_pretrained": str(depth_dir)})
    built = build_isd(config)  # strict about non-depth keys
    assert torch.equal(built.state_dict()["skill_head.2.weight"], src["skill_head.2.weight"])
    assert all(torch.equal(v, src[k]) for k, v in built.state_dict().items())
    with pytest.raises(InvalidInputError, match=rf"{path.name} holds no depth-model weights"):
        build_isd(TINY.model_copy(update={"pretrained": str(path)}))  # official file, no depth weights
    frames = torch.randint(0, 256, (2, 3, 48, 48), dtype=torch.uint8)
    target.depth_model.load_state_dict(source.depth_model.state_dict())
    source.eval(), target.eval()
    assert torch.allclose(source(frames, frames.flip(0)), target(frames, frames.flip(0)))


def test_official_keys_with_no_counterpart_are_reported(tmp_path) -> None:
    official = to_official_state_dict(InverseSkillDynamics(TINY))
    official["transformer.layers.9.norm1.weight"] = torch.zeros(4)
    del official["skill_proj.bias"]
    path = tmp_path / "idm.pt"
    torch.save(official, path)
    report = load_isd_weights(InverseSkillDynamics(TINY), path)
    assert report.unexpected == ["transformer.layers.9.norm1.weight"]
    assert [k for k in report.missing if not k.startswith("depth_model.")] == ["skill_head.2.bias"]
