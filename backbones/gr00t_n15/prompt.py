r"""The GR00T / Eagle 2.5 prompt: chat prefix, image placeholders, language, generation prompt.

The official Eagle 2.5 chat template (``chat_template.json`` of GR00T N1.5's ``eagle2_hg_model``) opens
with a default system turn when the conversation has none; then one user turn holds every camera view and
the instruction, and the Eagle processor expands each ``<image-k>`` placeholder to
``<image k><img><IMG_CONTEXT>*N</img>``::

    <|im_start|>system\nYou are a helpful assistant.<|im_end|>\n
    <|im_start|>user\n<image 1><img><IMG_CONTEXT>*N</img>...<image V><img>...</img>['instr']<|im_end|>\n
    <|im_start|>assistant\n

(LeRobot's N1.5 pipeline passes the language as ``str([instruction])``; we do the same.) Segments are
tokenized separately and concatenated; every boundary is a special token, so this equals tokenizing the
whole string. Rows are left-padded to the longest prompt of the batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from transformers import PreTrainedTokenizerBase

from backbones.gr00t_n15.tokenizer import IM_END, IM_START, IMAGE_CONTEXT, IMAGE_END, IMAGE_START
from framework.core.errors import InvalidInputError

# The system turn the official chat template inserts before a conversation that has none.
DEFAULT_SYSTEM_PROMPT = "You are a helpful assistant."


@dataclass
class Prompt:
    """A tokenized, left-padded batch of prompts.

    Attributes:
        input_ids: ``(B, T)`` long token ids (pad id at padding).
        attention_mask: ``(B, T)`` bool, True for real tokens.
        image_positions: ``(B, T)`` bool, True at the image placeholder tokens (``V * N`` per row).
        view_index: ``(B, T)`` long, the camera view a token belongs to (its ``<image v><img>...</img>``
            block), -1 elsewhere.
    """

    input_ids: torch.Tensor
    attention_mask: torch.Tensor
    image_positions: torch.Tensor
    view_index: torch.Tensor


class PromptBuilder:
    """Turns instructions into :class:`Prompt` batches for a fixed tokenizer.

    Args:
        tokenizer: A tokenizer knowing the chat markers, ``<img>``, ``</img>`` and ``<IMG_CONTEXT>``.

    Raises:
        InvalidInputError: A required special token is missing from the tokenizer.
    """

    def __init__(self, tokenizer: PreTrainedTokenizerBase) -> None:
        self.tokenizer = tokenizer
        vocab = tokenizer.get_vocab()
        missing = [t for t in (IM_START, IM_END, IMAGE_START, IMAGE_END, IMAGE_CONTEXT) if t not in vocab]
        if missing:
            name = getattr(tokenizer, "name_or_path", "")
            raise InvalidInputError(f"tokenizer {name!r} lacks the GR00T prompt tokens {missing}")
        self.image_token_id = int(vocab[IMAGE_CONTEXT])
        pad = tokenizer.pad_token_id
        self.pad_token_id = int(pad if pad is not None else tokenizer.eos_token_id or 0)
        system = f"{IM_START}system\n{DEFAULT_SYSTEM_PROMPT}{IM_END}\n"
        self._prefix = self._ids(f"{system}{IM_START}user\n")
        self._suffix = self._ids(f"{IM_END}\n{IM_START}assistant\n")
        self._image_end = self._ids(IMAGE_END)

    def _ids(self, text: str) -> list[int]:
        return list(self.tokenizer(text, add_special_tokens=False)["input_ids"])

    def _row(self, instruction: str, num_views: int, tokens_per_image: int) -> tuple[list[int], list[int]]:
        ids = list(self._prefix)
        views = [-1] * len(ids)
        for view in range(num_views):
            block = (
                self._ids(f"<image {view + 1}>{IMAGE_START}")
                + [self.image_token_id] * tokens_per_image
                + self._image_end
            )
            ids += block
            views += [view] * len(block)
        text = self._ids(str([instruction]))
        ids += text + self._suffix
        views += [-1] * (len(text) + len(self._suffix))
        return ids, views

    def __call__(self, instructions: list[str], num_views: int, tokens_per_image: int) -> Prompt:
        """Tokenize one prompt per instruction.

        Args:
            instructions: ``B`` instruction strings.
            num_views: Camera views ``V`` per sample.
            tokens_per_image: Image placeholder tokens ``N`` per view.

        Returns:
            The left-padded batch.
        """
        rows = [self._row(text, num_views, tokens_per_image) for text in instructions]
        length = max(len(ids) for ids, _ in rows)
        batch = len(rows)
        input_ids = torch.full((batch, length), self.pad_token_id, dtype=torch.long)
        attention_mask = torch.zeros((batch, length), dtype=torch.bool)
        view_index = torch.full((batch, length), -1, dtype=torch.long)
        for b, (ids, views) in enumerate(rows):
            start = length - len(ids)
            input_ids[b, start:] = torch.tensor(ids, dtype=torch.long)
            attention_mask[b, start:] = True
            view_index[b, start:] = torch.tensor(views, dtype=torch.long)
        image_positions = input_ids == self.image_token_id
        # Instruction text could contain the literal placeholder string; only the blocks we built count.
        image_positions &= view_index >= 0
        return Prompt(input_ids, attention_mask, image_positions, view_index)
