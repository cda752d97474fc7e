"""Low-precision weights for inference: the policy cast to bf16, as GR00T N1.5 is deployed.

Casting a policy's parameters is not enough on its own: fp32 tensors made inside the model (normalized
states, sinusoidal time encodings, cached fp32 demo features, noise) then meet bf16 layers, which PyTorch
refuses for e.g. LayerNorm on CPU (``mixed dtype (CPU): expect parameter to have scalar type of Float``).
:func:`cast_inputs_to_weights` puts a forward pre-hook on every module that owns floating parameters,
casting its floating tensor arguments to that dtype, so each layer computes in the dtype of its weights.
Training keeps fp32 weights under autocast (``train.mixed_precision``); this is for inference only.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
from torch.utils.hooks import RemovableHandle


def _caster(dtype: torch.dtype) -> Any:
    def cast(value: Any) -> Any:
        if isinstance(value, torch.Tensor) and value.is_floating_point() and value.dtype != dtype:
            return value.to(dtype)
        return value

    def hook(module: nn.Module, args: tuple, kwargs: dict) -> tuple[tuple, dict]:
        return tuple(cast(a) for a in args), {k: cast(v) for k, v in kwargs.items()}

    return hook


def cast_inputs_to_weights(model: nn.Module) -> list[RemovableHandle]:
    """Make every parameter-owning module cast its floating tensor inputs to its parameters' dtype.

    Args:
        model: Any module; submodules without parameters of their own (containers, attention wrappers)
            get no hook.

    Returns:
        The hook handles (``handle.remove()`` undoes one).
    """
    handles = []
    for module in model.modules():
        floating = [p for p in module.parameters(recurse=False) if p.is_floating_point()]
        if floating:
            handles.append(module.register_forward_pre_hook(_caster(floating[0].dtype), with_kwargs=True))
    return handles


def to_inference_dtype(policy: nn.Module, dtype: torch.dtype = torch.bfloat16) -> nn.Module:
    """Cast ``policy`` to ``dtype`` weights for inference (in place) with :func:`cast_inputs_to_weights`.

    Args:
        policy: A policy in eval mode (:class:`framework.policy.Policy`).
        dtype: Weight dtype (``torch.bfloat16`` or ``torch.float16``).

    Returns:
        The same module; every layer computes in ``dtype`` (tensors combined outside layers follow
        PyTorch's type promotion, e.g. the fp32 flow-matching integration of the actions).
    """
    if dtype not in (torch.bfloat16, torch.float16):
        raise ValueError(f"inference weights must be bfloat16 or float16, got {dtype}")
    policy.to(dtype)
    cast_inputs_to_weights(policy)
    return policy
