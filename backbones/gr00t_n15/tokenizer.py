"""Tokenizers of the VLM: an offline byte-level one built in code, or a local Hugging Face directory.

The offline tokenizer needs no download: each UTF-8 byte is one token (GPT-2's byte-to-unicode alphabet,
no merges), plus the special tokens the GR00T prompt uses (Qwen chat markers, Eagle's image markers and
the ``<IMG_CONTEXT>`` image placeholder whose embeddings are replaced by vision features).
"""

from __future__ import annotations

import functools

from tokenizers import Tokenizer, decoders, models, pre_tokenizers
from transformers import AutoTokenizer, PreTrainedTokenizerBase, PreTrainedTokenizerFast

from backbones.hub import resolve_pretrained
from framework.core.errors import InvalidInputError

PAD_TOKEN = "<|endoftext|>"  # Qwen's pad token
IM_START = "<|im_start|>"
IM_END = "<|im_end|>"
IMAGE_START = "<img>"
IMAGE_END = "</img>"
IMAGE_CONTEXT = "<IMG_CONTEXT>"  # the image placeholder token (Eagle's image_token)
SPECIAL_TOKENS = [PAD_TOKEN, IM_START, IM_END, IMAGE_START, IMAGE_END, IMAGE_CONTEXT, "<unk>", "<s>"]


@functools.lru_cache(maxsize=1)
def _offline_tokenizer_json() -> str:
    alphabet = pre_tokenizers.ByteLevel.alphabet()
    vocab = {char: index for index, char in enumerate(sorted(alphabet))}
    tokenizer = Tokenizer(models.BPE(vocab=vocab, merges=[], unk_token=None))
    tokenizer.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=True)
    tokenizer.decoder = decoders.ByteLevel()
    tokenizer.add_special_tokens(SPECIAL_TOKENS)
    return tokenizer.to_str()


def build_offline_tokenizer() -> PreTrainedTokenizerFast:
    """A byte-level tokenizer built in code (no files, no download).

    Returns:
        A fast tokenizer with 256 byte tokens followed by the special tokens (264 in all), left padding,
        ``pad_token`` ``<|endoftext|>`` and the image placeholder ``<IMG_CONTEXT>``.
    """
    tokenizer = PreTrainedTokenizerFast(
        tokenizer_object=Tokenizer.from_str(_offline_tokenizer_json()),
        pad_token=PAD_TOKEN,
        unk_token="<unk>",
        bos_token="<s>",
        eos_token=IM_END,
        padding_side="left",
    )
    return tokenizer


def load_tokenizer(directory: str | None) -> PreTrainedTokenizerBase:
    """The tokenizer of ``directory`` (a local Hugging Face tokenizer dir or Hub id), or the offline one.

    Args:
        directory: Local directory with ``tokenizer.json`` / ``vocab.json`` + ``merges.txt`` etc., a Hub id
            in the local Hugging Face cache (``backbones.hub.resolve_pretrained``), or None.

    Returns:
        A tokenizer with left padding and a pad token.

    Raises:
        InvalidInputError: The directory does not exist or holds no loadable tokenizer.
    """
    if directory is None:
        return build_offline_tokenizer()
    directory = str(resolve_pretrained(directory, "backbone.tokenizer"))
    try:
        tokenizer = AutoTokenizer.from_pretrained(directory, local_files_only=True, trust_remote_code=False)
    except (OSError, ValueError) as exc:
        raise InvalidInputError(f"{directory}: cannot load a tokenizer from this directory: {exc}") from exc
    tokenizer.padding_side = "left"
    if tokenizer.pad_token is None:
        tokenizer.pad_token = tokenizer.eos_token
    return tokenizer
