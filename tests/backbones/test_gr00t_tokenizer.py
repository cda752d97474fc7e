"""Tokenizers: the offline byte-level one and loading a local directory."""

from __future__ import annotations

import pytest

from backbones.gr00t_n15.dims import OFFLINE_VOCAB_SIZE, PRESETS
from backbones.gr00t_n15.tokenizer import SPECIAL_TOKENS, build_offline_tokenizer, load_tokenizer
from framework.core.errors import InvalidInputError


def test_offline_tokenizer_is_byte_level_with_special_tokens():
    tokenizer = build_offline_tokenizer()
    assert len(tokenizer) == 256 + len(SPECIAL_TOKENS) <= OFFLINE_VOCAB_SIZE
    assert PRESETS["tiny"].vocab_size == PRESETS["small"].vocab_size == OFFLINE_VOCAB_SIZE
    assert OFFLINE_VOCAB_SIZE % 64 == 0
    assert tokenizer.padding_side == "left" and tokenizer.pad_token == "<|endoftext|>"
    for token in SPECIAL_TOKENS:
        ids = tokenizer(token, add_special_tokens=False)["input_ids"]
        assert len(ids) == 1 and ids[0] >= 256, token
    text = "Grüß dich, 机器人! <img>"
    ids = tokenizer(text, add_special_tokens=False)["input_ids"]
    assert len(ids) == len(text[:-5].encode()) + 1  # one token per UTF-8 byte, one for <img>
    assert tokenizer.decode(ids) == text
    batch = tokenizer(["a", "abc"], padding=True, add_special_tokens=False)
    assert batch["input_ids"][0][:2] == [tokenizer.pad_token_id] * 2  # left padding


def test_load_tokenizer_from_a_local_directory(tmp_path):
    assert len(load_tokenizer(None)) == len(build_offline_tokenizer())
    build_offline_tokenizer().save_pretrained(tmp_path / "tok")
    loaded = load_tokenizer(str(tmp_path / "tok"))
    assert loaded.padding_side == "left"
    offline = build_offline_tokenizer()
    text = "<IMG_CONTEXT>hi <|im_end|>"
    assert (
        loaded(text, add_special_tokens=False)["input_ids"]
        == offline(text, add_special_tokens=False)["input_ids"]
    )
    assert len(loaded(text, add_special_tokens=False)["input_ids"]) == 5
    with pytest.raises(InvalidInputError, match="nowhere"):
        load_tokenizer(str(tmp_path / "nowhere"))
