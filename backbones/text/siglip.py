"""SigLIP's text tower (``SiglipTextModel``) as a frozen text encoder, one embedding per distinct text.

It pairs with the SigLIP image tower of the backbone. Full scale: a local Hugging Face checkpoint directory,
either a whole ``SiglipModel`` (e.g. ``google/siglip-so400m-patch14-224``: only its ``text_model.*`` weights
are read) or a ``SiglipTextModel``, with its tokenizer (``AutoTokenizer``; the SigLIP one needs the
``sentencepiece`` package). Tests and CPU runs: a tiny random-init tower (:data:`TINY_SIGLIP_TEXT`, drawn from
a fixed seed) with the backbone's offline byte-level tokenizer.

Texts are tokenized as SigLIP was trained: padded to ``max_length`` (64) on the right, no attention mask,
and the pooled output is the head over the last position (``pooler_output``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

from framework.core.errors import InvalidInputError

INIT_SEED = 0  # random-init weights are drawn from this seed: same config -> same weights
TINY_SIGLIP_TEXT: dict[str, Any] = dict(  # SiglipTextConfig fields of the random-init tower
    hidden_size=32,
    intermediate_size=64,
    num_hidden_layers=1,
    num_attention_heads=2,
    max_position_embeddings=64,
)
_WEIGHTS = ("model.safetensors", "model.safetensors.index.json", "pytorch_model.bin")


def _checkpoint_dir(path: str) -> Path:
    from backbones.hub import resolve_pretrained

    root = resolve_pretrained(path, "text encoder pretrained")
    if not (root / "config.json").is_file() or not any((root / name).is_file() for name in _WEIGHTS):
        raise InvalidInputError(
            f"text encoder dir {root} must hold config.json and model.safetensors (the Hugging Face layout "
            "of a SiglipModel such as google/siglip-so400m-patch14-224, or of a SiglipTextModel)"
        )
    return root


def _load_tokenizer(directory: str | None) -> Any:
    """``AutoTokenizer`` of a local dir, or the offline byte-level tokenizer for None (right padding)."""
    if directory is None:
        from backbones.gr00t_n15.tokenizer import build_offline_tokenizer

        tokenizer = build_offline_tokenizer()
    else:
        from transformers import AutoTokenizer

        from backbones.hub import resolve_pretrained

        directory = str(resolve_pretrained(directory, "text encoder tokenizer"))
        try:
            tokenizer = AutoTokenizer.from_pretrained(directory, local_files_only=True)
        except (OSError, ValueError, ImportError) as exc:
            raise InvalidInputError(f"{directory}: cannot load the text encoder's tokenizer: {exc}") from exc
    tokenizer.padding_side = "right"
    if tokenizer.pad_token is None:
        tokenizer.pad_token = tokenizer.eos_token
    return tokenizer


class FrozenTextEncoder(nn.Module):
    """SigLIP's text tower, frozen and in eval mode; each distinct text is encoded once (memoized).

    Args:
        pretrained: Local checkpoint directory (``SiglipModel`` or ``SiglipTextModel``, Hugging Face
            layout); None: the tiny random-init tower.
        tokenizer: Local tokenizer directory (None: ``pretrained`` itself, or the offline byte-level
            tokenizer for the random-init tower).
        max_length: Tokens per text (padded / truncated); at most the tower's position embeddings.
        max_memo: Distinct texts kept in the memo (it is cleared when full).

    Attributes:
        out_dim: Width of the text embeddings (the tower's ``projection_size``).
    """

    def __init__(
        self,
        pretrained: str | None = None,
        tokenizer: str | None = None,
        max_length: int = 64,
        max_memo: int = 4096,
    ) -> None:
        super().__init__()
        from transformers import SiglipTextConfig, SiglipTextModel

        self.tokenizer = _load_tokenizer(tokenizer if tokenizer is not None else pretrained)
        if pretrained is None:
            config = SiglipTextConfig(
                vocab_size=len(self.tokenizer),
                pad_token_id=self.tokenizer.pad_token_id,
                **TINY_SIGLIP_TEXT,
            )
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(INIT_SEED)
                model = SiglipTextModel(config)
        else:
            model, info = SiglipTextModel.from_pretrained(
                _checkpoint_dir(pretrained), local_files_only=True, output_loading_info=True
            )
            if info["missing_keys"] or info["mismatched_keys"]:
                raise InvalidInputError(
                    f"text encoder dir {pretrained}: missing text weights {info['missing_keys'][:5]}, "
                    f"mismatched {info['mismatched_keys'][:5]}"
                )
        if max_length > model.config.max_position_embeddings:
            positions = model.config.max_position_embeddings
            raise InvalidInputError(f"text max_length {max_length} exceeds the tower's {positions} positions")
        if len(self.tokenizer) > model.config.vocab_size:
            raise InvalidInputError(
                f"the text tokenizer has {len(self.tokenizer)} tokens, the tower {model.config.vocab_size}"
            )
        self.model = model.requires_grad_(False).eval()
        self.max_length = max_length
        self.max_memo = max_memo
        self.out_dim = int(getattr(model.config, "projection_size", None) or model.config.hidden_size)
        self._memo: dict[str, torch.Tensor] = {}

    def train(self, mode: bool = True) -> FrozenTextEncoder:
        """Always eval mode (the tower is frozen)."""
        super().train(False)
        return self

    def _apply(self, fn: Any, recurse: bool = True) -> FrozenTextEncoder:
        self._memo = {}  # .to() moves the weights: recompute on the new device / dtype
        return super()._apply(fn, recurse)

    def _load_from_state_dict(self, *args: Any, **kwargs: Any) -> None:
        self._memo = {}  # new weights: forget embeddings of the old ones
        super()._load_from_state_dict(*args, **kwargs)

    def forward(self, texts: Sequence[str]) -> torch.Tensor:
        """Embed texts.

        Args:
            texts: ``B`` strings.

        Returns:
            ``(B, out_dim)`` float32 pooled text embeddings (no gradient; not normalized).
        """
        missing = [t for t in dict.fromkeys(texts) if t not in self._memo]
        if missing:
            if len(self._memo) + len(missing) > self.max_memo:
                self._memo = {}
            device = self.model.get_input_embeddings().weight.device
            ids = self.tokenizer(
                missing,
                padding="max_length",
                max_length=self.max_length,
                truncation=True,
                return_tensors="pt",
            )["input_ids"].to(device)
            with contextlib.ExitStack() as stack:
                stack.enter_context(torch.no_grad())
                if device.type in ("cpu", "cuda", "xpu", "mps"):
                    stack.enter_context(torch.autocast(device_type=device.type, enabled=False))
                pooled = self.model(input_ids=ids).pooler_output.float()
            self._memo.update(zip(missing, pooled, strict=True))
        return torch.stack([self._memo[t] for t in texts])
