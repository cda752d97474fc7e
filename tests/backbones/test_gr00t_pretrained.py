"""Official-layout checkpoints: sharded round trip, load report, config checks, error messages."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file

from backbones.gr00t_n15.config import Gr00tN15Config
from backbones.gr00t_n15.pretrained import (
    INDEX_FILE,
    is_ignored,
    load_official_weights,
    save_official_checkpoint,
)
from framework.core.errors import DatasetError, InvalidInputError


def _equal_states(a, b) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.fixture
def saved(tmp_path, build_tiny):
    source = build_tiny(seed=1)
    directory = tmp_path / "gr00t"
    save_official_checkpoint(source, directory, max_shard_bytes=400_000)
    return source, directory


def _index(directory: Path) -> dict:
    return json.loads((directory / INDEX_FILE).read_text())


def test_round_trip_through_sharded_official_layout(saved, build_tiny):
    source, directory = saved
    shards = sorted(p.name for p in directory.glob("*.safetensors"))
    assert len(shards) >= 3
    assert shards[0] == f"model-00001-of-{len(shards):05d}.safetensors"
    index = _index(directory)
    assert set(index["weight_map"]) == set(source.state_dict())
    assert set(index["weight_map"].values()) == set(shards)
    assert index["metadata"]["total_size"] == sum(v.numel() * 4 for v in source.state_dict().values())
    config = json.loads((directory / "config.json").read_text())
    assert config["model_type"] == "gr00t_n1_5" and config["architectures"] == ["GR00T_N1_5"]
    assert config["backbone_cfg"]["select_layer"] == 2 and config["backbone_cfg"]["project_to_dim"] is None
    head = config["action_head_cfg"]
    assert (
        head["diffusion_model_cfg"]["num_layers"] == 2
        and head["diffusion_model_cfg"]["norm_type"] == "ada_norm"
    )
    assert head["vl_self_attention_cfg"]["num_layers"] == 1
    assert (head["max_state_dim"], head["max_action_dim"], head["action_dim"]) == (64, 32, 32)
    assert (config["action_horizon"], config["action_dim"]) == (16, 32)

    target = build_tiny(seed=2)
    assert not _equal_states(source, target)
    report = load_official_weights(target, directory, strict=True)
    assert report.ok and report.loaded == len(source.state_dict())
    assert report.missing == [] and report.unexpected == [] and report.ignored == []
    assert _equal_states(source, target)


def test_missing_unexpected_ignored_and_mismatched_keys_are_reported_by_name(saved, build_tiny):
    source, directory = saved
    index = _index(directory)
    dropped = "action_head.action_decoder.layer2.b"
    shard = directory / index["weight_map"].pop(dropped)
    tensors = load_file(str(shard))
    del tensors[dropped]
    save_file(tensors, str(shard))
    wrong = "action_head.future_tokens.weight"
    extra = {
        "action_head.flare_head.weight": torch.zeros(3, 3),  # unexpected
        "backbone.eagle_model.language_model.lm_head.weight": torch.zeros(320, 64),  # ignored
        "backbone.eagle_model.language_model.model.layers.2.mlp.up_proj.weight": torch.zeros(
            128, 64
        ),  # ignored
        "backbone.eagle_model.language_model.model.layers.13.input_layernorm.weight": torch.zeros(
            64
        ),  # ignored
        "backbone.eagle_model.vision_model.vision_model.head.probe": torch.zeros(1, 1, 32),  # ignored
    }
    save_file(extra, str(directory / "extra.safetensors"))
    index["weight_map"].update(dict.fromkeys(extra, "extra.safetensors"))
    # A tensor whose shape differs (as a vocabulary-size mismatch would) is reported, not a crash.
    shard = directory / index["weight_map"][wrong]
    tensors = load_file(str(shard))
    tensors[wrong] = torch.zeros(5, 64)
    save_file(tensors, str(shard))
    (directory / INDEX_FILE).write_text(json.dumps(index))

    target = build_tiny(seed=2)
    before = target.state_dict()[dropped].clone()
    report = load_official_weights(target, directory)
    assert report.missing == [dropped]  # the mis-shaped key is listed under `mismatched` instead
    assert report.unexpected == ["action_head.flare_head.weight"]
    assert sorted(report.ignored) == sorted(k for k in extra if k != "action_head.flare_head.weight")
    assert report.mismatched == [f"{wrong}: checkpoint (5, 64) vs model (4, 64)"]
    assert report.loaded == len(source.state_dict()) - 2
    assert torch.equal(target.state_dict()[dropped], before)  # a missing key keeps its current value
    text = str(report)
    assert dropped in text and "action_head.flare_head.weight" in text and "ignored 4" in text
    with pytest.raises(DatasetError, match="flare_head"):
        load_official_weights(build_tiny(seed=2), directory, strict=True)


def test_ignore_list_covers_only_unused_official_keys():
    assert is_ignored("backbone.eagle_model.language_model.lm_head.weight", 12)
    assert is_ignored("backbone.eagle_model.language_model.model.layers.12.self_attn.q_proj.weight", 12)
    assert is_ignored("backbone.eagle_model.language_model.model.layers.27.mlp.up_proj.weight", 12)
    assert not is_ignored("backbone.eagle_model.language_model.model.layers.11.mlp.up_proj.weight", 12)
    assert not is_ignored("backbone.eagle_model.language_model.model.norm.weight", 12)
    assert not is_ignored("backbone.eagle_model.vision_model.vision_model.post_layernorm.weight", 12)


def test_config_mismatch_names_the_file_and_the_field(saved, build_tiny):
    _, directory = saved
    config = json.loads((directory / "config.json").read_text())
    config["action_head_cfg"]["diffusion_model_cfg"]["num_layers"] = 16
    config["action_head_cfg"]["max_state_dim"] = 128
    (directory / "config.json").write_text(json.dumps(config))
    with pytest.raises(DatasetError) as info:
        load_official_weights(build_tiny(), directory)
    message = str(info.value)
    assert str(directory / "config.json") in message
    assert "action_head_cfg.diffusion_model_cfg.num_layers is 16" in message
    assert "action_head_cfg.max_state_dim is 128" in message


def test_a_deeper_checkpoint_loads_into_a_shallower_llm(saved, build_tiny):
    source, directory = saved
    target = build_tiny(select_layer=1)
    report = load_official_weights(target, directory)
    assert report.ok and report.unexpected == []
    assert all(".layers.1." in k for k in report.ignored) and report.ignored
    key = "backbone.eagle_model.language_model.model.layers.0.mlp.up_proj.weight"
    assert torch.equal(target.state_dict()[key], source.state_dict()[key])


def test_single_file_bf16_checkpoint_is_cast(tmp_path, build_tiny):
    source = build_tiny(seed=1)
    directory = tmp_path / "single"
    save_official_checkpoint(source, directory)
    (directory / INDEX_FILE).unlink()
    only = next(directory.glob("model-*.safetensors"))
    tensors = {k: v.to(torch.bfloat16) for k, v in load_file(str(only)).items()}
    only.unlink()
    save_file(tensors, str(directory / "model.safetensors"))
    target = build_tiny(seed=2)
    report = load_official_weights(target, directory, strict=True)
    assert report.loaded == len(tensors)
    key = "action_head.model.proj_out_2.weight"
    assert target.state_dict()[key].dtype == torch.float32
    torch.testing.assert_close(target.state_dict()[key], source.state_dict()[key].to(torch.bfloat16).float())


def test_missing_files_raise_invalid_input_naming_the_path(tmp_path, saved, build_tiny):
    model = build_tiny()
    with pytest.raises(InvalidInputError, match="does not exist"):
        load_official_weights(model, tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InvalidInputError, match=r"config\.json"):
        load_official_weights(model, empty)
    (empty / "config.json").write_text("{}")
    with pytest.raises(InvalidInputError, match=r"no model\.safetensors\.index\.json"):
        load_official_weights(model, empty)
    _, directory = saved
    shard = sorted(directory.glob("model-*.safetensors"))[-1]
    shard.unlink()
    with pytest.raises(InvalidInputError, match=shard.name):
        load_official_weights(model, directory)


def test_config_build_loads_pretrained(saved):
    source, directory = saved
    model = Gr00tN15Config(size="tiny", pretrained=str(directory)).build()
    state = model.state_dict()
    assert all(torch.equal(state[k], v) for k, v in source.state_dict().items())
    assert not any(p.requires_grad for p in model.backbone.eagle_model.language_model.parameters())


def test_lerobot_checkpoint_with_only_lm_head_fills_the_token_embeddings(tmp_path, build_tiny):
    # LeRobot saves GrootPolicy under `_groot_model.` and safetensors keeps one tensor of the tied
    # embed_tokens / lm_head pair of Qwen3-1.7B: here only lm_head, holding the embedding rows.
    source = build_tiny(seed=4)
    embed = "backbone.eagle_model.language_model.model.embed_tokens.weight"
    state = {f"_groot_model.{k}": v.clone() for k, v in source.state_dict().items() if k != embed}
    state["_groot_model.backbone.eagle_model.language_model.lm_head.weight"] = source.state_dict()[
        embed
    ].clone()
    directory = tmp_path / "lerobot"
    directory.mkdir()
    save_file(state, str(directory / "model.safetensors"))
    save_official_checkpoint(source, tmp_path / "official")
    (directory / "config.json").write_text((tmp_path / "official" / "config.json").read_text())
    target = build_tiny(seed=5)
    report = load_official_weights(target, directory, strict=True)
    assert report.ok and not report.missing
    assert torch.equal(target.state_dict()[embed], source.state_dict()[embed])


def test_official_weights_without_their_tokenizer_are_a_config_error(tmp_path):
    with pytest.raises(ValueError, match=r"backbone\.tokenizer"):
        Gr00tN15Config(size="n1.5", pretrained=str(tmp_path))
    Gr00tN15Config(size="n1.5", pretrained=str(tmp_path), tokenizer=str(tmp_path))  # with it: fine


def test_missing_keys_fail_the_n15_preset_by_default_and_are_reported_otherwise(saved):
    _, directory = saved
    official = Gr00tN15Config(size="n1.5", pretrained=str(directory), tokenizer=str(directory))
    assert official.load_is_strict()
    assert not Gr00tN15Config(
        size="n1.5", pretrained=str(directory), tokenizer="t", strict_load=False
    ).load_is_strict()
    # The CPU presets (our own checkpoints) load non-strictly unless asked.
    assert not Gr00tN15Config(size="tiny", pretrained=str(directory)).load_is_strict()
    shard = sorted(directory.glob("model-*.safetensors"))[0]
    kept = dict(list(load_file(str(shard)).items())[1:])
    save_file(kept, str(shard))
    index = _index(directory)
    dropped = next(k for k, f in index["weight_map"].items() if f == shard.name and k not in kept)
    index["weight_map"].pop(dropped)
    (directory / INDEX_FILE).write_text(json.dumps(index))
    with pytest.raises(DatasetError, match="strict load"):
        Gr00tN15Config(size="tiny", pretrained=str(directory), strict_load=True).build()
    model = Gr00tN15Config(size="tiny", pretrained=str(directory)).build()
    assert model is not None
