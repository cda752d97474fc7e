"""UniSkill ISD network (backbones/uniskill): shapes, freezing, sensitivity, weights loading."""

from __future__ import annotations

import pytest
import torch
from pydantic import ValidationError
from safetensors.torch import save_file

from backbones.uniskill.config import ISD_PRESETS, ISDConfig
from backbones.uniskill.isd import InverseSkillDynamics, build_isd, load_isd_weights
from framework.core.errors import InvalidInputError

TINY = ISDConfig(size="tiny")


@pytest.fixture(scope="module")
def isd() -> InverseSkillDynamics:
    return build_isd(TINY)


def _frames(seed: int, b: int = 2, h: int = 48, w: int = 80) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (b, 3, h, w), generator=gen, dtype=torch.uint8)


def _perturbed_state(model: InverseSkillDynamics) -> dict[str, torch.Tensor]:
    """The model's state dict with every float tensor shifted by noise (so that it differs from init)."""
    gen = torch.Generator().manual_seed(7)
    return {
        k: (
            v + 0.05 * torch.randn(v.shape, generator=gen) if v.is_floating_point() else v.clone()
        ).contiguous()
        for k, v in model.state_dict().items()
    }


def test_tiny_shapes_and_dims(isd: InverseSkillDynamics) -> None:
    skill = isd(_frames(0), _frames(1))
    assert skill.shape == (2, 64) and skill.dtype == torch.float32
    assert torch.isfinite(skill).all()
    assert isd.num_tokens == (ISD_PRESETS["tiny"]["idm_resolution"] // 16) ** 2
    assert isd.skill_token(skill).shape == (2, 1, ISD_PRESETS["tiny"]["out_dim"])
    depth = isd.depth(torch.rand(2, 3, isd.resolution, isd.resolution))
    assert depth.shape == (2, 1, isd.resolution, isd.resolution)
    assert depth.min() >= 0 and depth.max() <= 1 and depth.std() > 1e-3
    # another input size gives the same shapes (frames are resized to idm_resolution)
    assert isd(_frames(2, b=1, h=120, w=90), _frames(3, b=1, h=120, w=90)).shape == (1, 64)


def test_frozen_keeps_eval_and_no_grads(isd: InverseSkillDynamics) -> None:
    assert not any(p.requires_grad for p in isd.parameters())
    isd.train()
    assert not isd.training and not any(m.training for m in isd.modules())
    skill = isd(_frames(0), _frames(1))
    assert not skill.requires_grad and skill.grad_fn is None


def test_unfrozen_trains_but_depth_model_stays_frozen() -> None:
    model = InverseSkillDynamics(ISDConfig(size="tiny", frozen=False))
    model.train()
    assert model.training and model.blocks[0].training and not model.depth_model.training
    assert not any(p.requires_grad for p in model.depth_model.parameters())
    model(_frames(0), _frames(1)).square().sum().backward()
    assert model.rgb.embedder.embedder.convolution.weight.grad is not None
    assert all(p.grad is not None for p in model.blocks.parameters())
    assert all(p.grad is None for p in model.depth_model.parameters())


def test_different_pairs_give_different_skills(isd: InverseSkillDynamics) -> None:
    a, b, c = _frames(0), _frames(1), _frames(2)
    ab = isd(a, b)
    assert torch.equal(ab, isd(a, b))  # deterministic
    assert (ab - isd(b, a)).abs().max() > 1e-3  # order matters (causal temporal attention, last frame read)
    assert (ab - isd(a, c)).abs().max() > 1e-3
    assert (ab[0] - ab[1]).abs().max() > 1e-3
    # each sample is computed independently of the rest of the batch
    torch.testing.assert_close(isd(a[:1], b[:1]), ab[:1], rtol=1e-4, atol=1e-5)


def test_same_config_gives_same_random_init() -> None:
    one, two = InverseSkillDynamics(TINY), InverseSkillDynamics(TINY)
    for (name, p), q in zip(one.state_dict().items(), two.state_dict().values(), strict=True):
        assert torch.equal(p, q), name


@pytest.mark.parametrize("suffix", [".pt", ".pth", ".safetensors"])
def test_weights_round_trip(isd: InverseSkillDynamics, tmp_path, suffix: str) -> None:
    state = _perturbed_state(isd)
    path = tmp_path / f"idm{suffix}"
    if suffix == ".safetensors":
        save_file(state, str(path))
    else:
        torch.save({"state_dict": {f"module.{k}": v for k, v in state.items()}}, path)  # wrapped checkpoint
    fresh = InverseSkillDynamics(TINY)
    a, b = _frames(0), _frames(1)
    before = fresh(a, b)
    report = load_isd_weights(fresh, path)
    assert report.ok and report.loaded == len(state), str(report)
    for k, v in fresh.state_dict().items():
        assert torch.equal(v, state[k]), k
    after = fresh(a, b)
    assert (after - before).abs().max() > 1e-3
    assert not any(p.requires_grad for p in fresh.parameters())
    built = build_isd(TINY.model_copy(update={"pretrained": str(path)}))
    torch.testing.assert_close(built(a, b), after)


def test_missing_unexpected_and_mismatched_report(isd: InverseSkillDynamics, tmp_path) -> None:
    state = _perturbed_state(isd)
    dropped = ["blocks.0.mlp.0.weight", "skill_head.2.bias"]
    for key in dropped:
        del state[key]
    state["extra.weight"] = torch.zeros(3)
    state["skill_head.1.weight"] = torch.zeros(5)  # wrong shape
    path = tmp_path / "partial.pth"
    torch.save(state, path)
    fresh = InverseSkillDynamics(TINY)
    kept = fresh.state_dict()["skill_head.2.bias"].clone()
    report = load_isd_weights(fresh, path)
    assert not report.ok
    assert report.missing == sorted(dropped)
    assert report.unexpected == ["extra.weight"]
    assert len(report.mismatched) == 1 and report.mismatched[0].startswith("skill_head.1.weight: file (5,)")
    assert report.loaded == len(state) - 2
    assert torch.equal(fresh.state_dict()["skill_head.2.bias"], kept)  # missing keys keep their values
    assert "missing 2" in str(report)
    with pytest.raises(InvalidInputError, match=r"partial\.pth"):
        build_isd(TINY.model_copy(update={"pretrained": str(path)}))


def _depth_dir(tmp_path, seed: int = 3):
    """A local HF directory of a tiny Depth Anything model whose weights differ from the ISD's random init."""
    from transformers import DepthAnythingForDepthEstimation

    from backbones.uniskill.isd import _depth_config

    torch.manual_seed(seed)
    model = DepthAnythingForDepthEstimation(_depth_config("tiny"))
    with torch.no_grad():
        for value in model.parameters():
            value.add_(0.05)
    model.save_pretrained(tmp_path / "depth")
    return tmp_path / "depth", model.state_dict()


def test_depth_keys_may_be_absent_from_the_file_with_depth_pretrained(isd, tmp_path) -> None:
    state = {k: v for k, v in _perturbed_state(isd).items() if not k.startswith("depth_model.")}
    path = tmp_path / "no_depth.pt"
    torch.save(state, path)
    depth_dir, depth_state = _depth_dir(tmp_path)
    config = TINY.model_copy(update={"pretrained": str(path), "depth_pretrained": str(depth_dir)})
    model = build_isd(config)
    assert torch.equal(model.state_dict()["skill_head.1.weight"], state["skill_head.1.weight"])
    for key, value in depth_state.items():  # the depth model is the directory's, not a random one
        assert torch.equal(model.depth_model.state_dict()[key], value), key


def test_a_file_without_depth_weights_and_no_depth_pretrained_is_refused(isd, tmp_path) -> None:
    state = {k: v for k, v in _perturbed_state(isd).items() if not k.startswith("depth_model.")}
    path = tmp_path / "no_depth.pt"
    torch.save(state, path)
    with pytest.raises(
        InvalidInputError, match=r"no_depth\.pt holds no depth-model weights.*depth_pretrained"
    ):
        build_isd(TINY.model_copy(update={"pretrained": str(path)}))


def test_depth_pretrained_must_be_a_local_model_dir(tmp_path) -> None:
    (tmp_path / "nowhere").mkdir()  # a directory, but no config.json: not a Hugging Face model
    with pytest.raises(InvalidInputError, match=r"depth_pretrained: .*nowhere is not a local"):
        build_isd(TINY.model_copy(update={"depth_pretrained": str(tmp_path / "nowhere")}))
    with pytest.raises(InvalidInputError, match=r"depth_pretrained.*not found"):  # no such path, no Hub id
        build_isd(TINY.model_copy(update={"depth_pretrained": str(tmp_path / "missing")}))


def test_a_full_isd_without_weights_warns_at_build() -> None:
    from framework.core.errors import RandomFrozenWeightsWarning

    # the full ISD is 45 M parameters; build it on the meta device (the warning comes before any compute)
    with torch.device("meta"), pytest.warns(RandomFrozenWeightsWarning, match="UniSkill ISD.*isd_pretrained"):
        build_isd(ISDConfig(size="full"))


@pytest.mark.parametrize(
    ("name", "content"),
    [
        ("missing.pt", None),
        ("idm.bin", b"x"),
        ("garbage.pth", b"not a pickle"),
        ("bad.safetensors", b"\x00" * 16),
    ],
)
def test_bad_weights_file_raises_naming_it(isd: InverseSkillDynamics, tmp_path, name: str, content) -> None:
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InvalidInputError, match=name.replace(".", r"\.")):
        load_isd_weights(isd, path)


def test_non_state_dict_file_raises(isd: InverseSkillDynamics, tmp_path) -> None:
    for i, obj in enumerate([[torch.zeros(2)], {"a": 1}, {}]):
        path = tmp_path / f"odd{i}.pt"
        torch.save(obj, path)
        with pytest.raises(InvalidInputError, match=rf"odd{i}\.pt"):
            load_isd_weights(isd, path)


def test_bad_frames_raise(isd: InverseSkillDynamics) -> None:
    with pytest.raises(InvalidInputError, match="uint8"):
        isd(_frames(0).float(), _frames(1))
    with pytest.raises(InvalidInputError, match="batch"):
        isd(_frames(0, b=2), _frames(1, b=3))


def test_config_presets_and_validation() -> None:
    assert ISDConfig().resolved() == ISD_PRESETS["full"]
    full = ISD_PRESETS["full"]
    assert (full["num_layers"], full["num_heads"], full["hidden_dim"]) == (8, 4, 256)
    assert (full["skill_dim"], full["out_dim"], full["idm_resolution"]) == (64, 768, 224)
    assert ISDConfig(size="tiny", num_layers=3).resolved()["num_layers"] == 3
    assert ISDConfig().frozen
    with pytest.raises(ValueError, match="divisible"):
        ISDConfig(size="tiny", num_heads=3).resolved()
    with pytest.raises(ValueError, match="multiple of 32"):
        ISDConfig(size="tiny", idm_resolution=48).resolved()
    with pytest.raises(ValidationError):
        ISDConfig(size="big")
    with pytest.raises(ValidationError):
        ISDConfig(depth="yes")
