"""Scaled dot-product attention for every model of the project, with a CPU fast path for low precision.

On CPU, PyTorch's SDPA kernels are slower in bf16 than in fp32 at the sequence lengths of the embedded
default (torch 2.13, 2 cores, forward + backward, median of 10): ``(B, H, L, d) = (8, 4, 137, 64)``
(the ``small`` LLM) 9.0 ms bf16 vs 4.3 ms computed in fp32 including the casts; ``(24, 3, 64, 64)`` (the
``small`` SigLIP) 7.2 vs 2.8 ms; ``(8, 4, 49, 64)`` (the ``small`` DiT) 3.2 vs 1.0 ms; while at
``(8, 16, 300, 128)`` bf16 wins (116 vs 124 ms). So low-precision attention on CPU whose score matrix
has at most :data:`CPU_UPCAST_MAX_SCORES` entries per head runs in fp32 (CPU autocast, which lists
SDPA among its bf16 ops, is switched off around it) and is cast back; anything else
(every GPU, long sequences) calls SDPA unchanged. Computing in fp32 is never less accurate.

The same policy covers the transformers models (SigLIP, Qwen3): :data:`TRANSFORMERS_SDPA` is registered in
transformers' ``AttentionInterface`` and selected by :func:`transformers_attention` for ``"sdpa"``.
"""

from __future__ import annotations

import os
from typing import Any

import torch
import torch.nn.functional as F
from transformers import AttentionInterface
from transformers.integrations.sdpa_attention import sdpa_attention_forward
from transformers.masking_utils import AttentionMaskInterface, sdpa_mask

# Largest L_q * L_k computed in fp32 on CPU (measured crossover between 137^2 and 300^2, module docstring);
# DCVLA_CPU_ATTENTION_UPCAST=0 switches the fp32 path off (to reproduce the bf16-kernel figures).
CPU_UPCAST_MAX_SCORES = 0 if os.environ.get("DCVLA_CPU_ATTENTION_UPCAST", "1") == "0" else 256 * 256
TRANSFORMERS_SDPA = "dcvla_sdpa"  # name of the registered transformers attention function
_LOW_PRECISION = (torch.bfloat16, torch.float16)


def upcasts(query: torch.Tensor, key: torch.Tensor) -> bool:
    """Whether attention over these inputs is computed in fp32: CPU, short sequences, low precision.

    Low precision: the inputs' dtype, or CPU autocast's for fp32 inputs.

    Args:
        query: ``(..., L_q, d)``.
        key: ``(..., L_k, d)``.
    """
    if query.device.type != "cpu" or query.shape[-2] * key.shape[-2] > CPU_UPCAST_MAX_SCORES:
        return False
    return _compute_dtype(query) in _LOW_PRECISION


def _compute_dtype(tensor: torch.Tensor) -> torch.dtype:
    """The dtype SDPA would compute in: CPU autocast casts fp32 inputs to its own.

    (Qwen3's q/k come out of an fp32 RMSNorm weight as fp32 even under bf16 autocast.)
    """
    if tensor.dtype == torch.float32 and torch.is_autocast_enabled("cpu"):
        return torch.get_autocast_dtype("cpu")
    return tensor.dtype


def _no_autocast() -> torch.autocast:
    """CPU autocast off: it would cast the fp32 inputs of SDPA straight back to bf16."""
    return torch.autocast("cpu", enabled=False)


def _float(mask: torch.Tensor | None) -> torch.Tensor | None:
    """An additive low-precision mask in fp32 (a bool mask unchanged)."""
    if mask is None or mask.dtype == torch.bool:
        return mask
    return mask.float()


def scaled_dot_product_attention(
    query: torch.Tensor,
    key: torch.Tensor,
    value: torch.Tensor,
    attn_mask: torch.Tensor | None = None,
    dropout_p: float = 0.0,
    scale: float | None = None,
) -> torch.Tensor:
    """``F.scaled_dot_product_attention``, in fp32 where :func:`upcasts` says so.

    Args:
        query: ``(B, H, L_q, d)``.
        key: ``(B, H, L_k, d)``.
        value: ``(B, H, L_k, d_v)``.
        attn_mask: Broadcastable to ``(B, H, L_q, L_k)``: bool (True: may attend) or additive float.
        dropout_p: Attention dropout probability (training only; the caller passes 0 in eval).
        scale: Score scale (None: ``1 / sqrt(d)``).

    Returns:
        ``(B, H, L_q, d_v)`` in the dtype SDPA would have computed in (``query``'s, or autocast's).
    """
    if not upcasts(query, key):
        return F.scaled_dot_product_attention(
            query, key, value, attn_mask=attn_mask, dropout_p=dropout_p, scale=scale
        )
    mask = _float(attn_mask)
    with _no_autocast():
        out = F.scaled_dot_product_attention(
            query.float(), key.float(), value.float(), attn_mask=mask, dropout_p=dropout_p, scale=scale
        )
    return out.to(_compute_dtype(query))


def _transformers_sdpa(
    module: torch.nn.Module,
    query: torch.Tensor,
    key: torch.Tensor,
    value: torch.Tensor,
    attention_mask: torch.Tensor | None,
    **kwargs: Any,
) -> tuple[torch.Tensor, None]:
    """Transformers' own SDPA attention (GQA, mask slicing, causal flag), in fp32 where :func:`upcasts`.

    Args:
        module: The calling attention layer.
        query: ``(B, H, L_q, d)``.
        key: ``(B, H_kv, L_k, d)``.
        value: ``(B, H_kv, L_k, d)``.
        attention_mask: ``(B, 1, L_q, L_k)`` or None.
        **kwargs: ``dropout``, ``scaling``, ``is_causal`` and the model's extra arguments.

    Returns:
        ``(B, L_q, H, d)`` attention output (transformers' layout) in the dtype SDPA would have
        computed in, and None.
    """
    if not upcasts(query, key):
        return sdpa_attention_forward(module, query, key, value, attention_mask, **kwargs)
    with _no_autocast():
        out, _ = sdpa_attention_forward(
            module, query.float(), key.float(), value.float(), _float(attention_mask), **kwargs
        )
    return out.to(_compute_dtype(query)), None


AttentionInterface.register(TRANSFORMERS_SDPA, _transformers_sdpa)
AttentionMaskInterface.register(TRANSFORMERS_SDPA, sdpa_mask)


def transformers_attention(attn_implementation: str) -> str:
    """The transformers ``attn_implementation`` for a config value: ``"sdpa"`` -> this module's wrapper.

    Args:
        attn_implementation: ``"sdpa"`` or ``"eager"`` (the backbone config field).
    """
    return TRANSFORMERS_SDPA if attn_implementation == "sdpa" else attn_implementation
