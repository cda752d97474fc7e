"""Normalization of state/action features with dataset statistics.

Modes, per feature key:

- ``"min_max"``: ``x' = 2 (x - min) / (max - min) - 1``, mapping [min, max] to [-1, 1]. A dimension whose
  range is below ``eps`` (a constant dimension, e.g. a fixed orientation) maps to 0, and unnormalizing
  it gives back ``min`` (the constant).
- ``"mean_std"``: ``x' = (x - mean) / (std + eps)``; a constant dimension maps to 0 and back to ``mean``.
- ``"identity"``: unchanged.

Works on numpy arrays and torch tensors of shape (..., D); the output has the input's type, dtype and
device. :meth:`Normalizer.to_dict` / :meth:`Normalizer.from_dict` give a JSON-serializable form that run
directories and checkpoints store, so a policy normalizes at inference exactly as in training.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
import torch

NormMode = Literal["min_max", "mean_std", "identity"]
MODES: tuple[str, ...] = ("min_max", "mean_std", "identity")  # accepted modes
EPS = 1e-8  # ranges/stds at or below this count as constant dimensions


class Normalizer:
    """Normalizes and unnormalizes named features with per-dimension statistics.

    Args:
        stats: ``{feature: {"min", "max", "mean", "std", ...}}`` as in ``meta/stats.json`` (lists or
            arrays; extra stat keys are ignored).
        keys: ``{feature: mode}`` for every feature this normalizer handles.
    """

    def __init__(self, stats: Mapping[str, Mapping[str, Any]], keys: Mapping[str, str]) -> None:
        self.modes: dict[str, str] = {}
        self._params: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for key, mode in keys.items():
            if mode not in MODES:
                raise ValueError(f"normalization mode for {key!r} must be one of {MODES}, got {mode!r}")
            self.modes[key] = mode
            if mode == "identity":
                continue
            if key not in stats:
                raise KeyError(f"no statistics for feature {key!r} (have {sorted(stats)})")
            needed = ("min", "max") if mode == "min_max" else ("mean", "std")
            missing = [n for n in needed if n not in stats[key]]
            if missing:
                raise KeyError(f"statistics of {key!r} lack {missing} needed by mode {mode!r}")
            a, b = (np.asarray(stats[key][n], dtype=np.float64).reshape(-1) for n in needed)
            if mode == "min_max":
                span = b - a
                constant = span <= EPS
                offset, scale = a + span / 2, np.where(constant, 1.0, span / 2)
            else:
                constant = b <= EPS
                offset, scale = a, b + EPS
            self._params[key] = (offset, scale, constant)

    def __contains__(self, key: str) -> bool:
        return key in self.modes

    def _apply(self, key: str, x: Any, inverse: bool) -> Any:
        if key not in self.modes:
            raise KeyError(
                f"feature {key!r} is not normalized by this normalizer (have {sorted(self.modes)})"
            )
        if self.modes[key] == "identity":
            return x
        offset, scale, constant = self._params[key]
        if x.shape[-1] != offset.shape[0]:
            raise ValueError(f"{key}: expected last dimension {offset.shape[0]}, got shape {tuple(x.shape)}")
        if isinstance(x, torch.Tensor):
            dtype = x.dtype if x.is_floating_point() else torch.float32
            offset_t = torch.as_tensor(offset, dtype=dtype, device=x.device)
            scale_t = torch.as_tensor(scale, dtype=dtype, device=x.device)
            keep = torch.as_tensor(~constant, device=x.device)
            x = x.to(dtype)
            if inverse:
                return torch.where(keep, x * scale_t + offset_t, offset_t)
            return torch.where(keep, (x - offset_t) / scale_t, torch.zeros_like(x))
        x = np.asarray(x)
        dtype = x.dtype if np.issubdtype(x.dtype, np.floating) else np.float32
        x64 = x.astype(np.float64)
        if inverse:
            out = np.where(constant, offset, x64 * scale + offset)
        else:
            out = np.where(constant, 0.0, (x64 - offset) / scale)
        return out.astype(dtype)

    def normalize(self, key: str, x: Any) -> Any:
        """Normalize a feature.

        Args:
            key: Feature name, e.g. ``"action"``.
            x: numpy array or torch tensor (..., D).

        Returns:
            Same type and shape, floating point.
        """
        return self._apply(key, x, inverse=False)

    def unnormalize(self, key: str, x: Any) -> Any:
        """Invert :meth:`normalize`.

        Args:
            key: Feature name.
            x: numpy array or torch tensor (..., D) of normalized values.

        Returns:
            Same type and shape, in the feature's original units.
        """
        return self._apply(key, x, inverse=True)

    def to_dict(self) -> dict:
        """A JSON-serializable form: ``{"version": 1, "features": {key: {"mode", "stats"}}}``."""
        features: dict[str, dict] = {}
        for key, mode in self.modes.items():
            entry: dict[str, Any] = {"mode": mode}
            if mode != "identity":
                offset, scale, constant = self._params[key]
                entry["offset"] = offset.tolist()
                entry["scale"] = scale.tolist()
                entry["constant"] = constant.tolist()
            features[key] = entry
        return {"version": 1, "features": features}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Normalizer:
        """Rebuild a normalizer saved with :meth:`to_dict`.

        Args:
            data: The dict returned by :meth:`to_dict` (e.g. loaded from JSON).

        Returns:
            A normalizer that maps exactly as the saved one.
        """
        if data.get("version") != 1 or "features" not in data:
            raise ValueError("not a saved Normalizer (expected {'version': 1, 'features': {...}})")
        out = cls({}, {})
        for key, entry in data["features"].items():
            mode = entry["mode"]
            if mode not in MODES:
                raise ValueError(f"saved normalizer: unknown mode {mode!r} for {key!r}")
            out.modes[key] = mode
            if mode != "identity":
                out._params[key] = (
                    np.asarray(entry["offset"], dtype=np.float64),
                    np.asarray(entry["scale"], dtype=np.float64),
                    np.asarray(entry["constant"], dtype=bool),
                )
        return out
