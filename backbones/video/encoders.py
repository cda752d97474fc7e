"""Demo-video encoders: V-JEPA 2 (``VJEPA2Model``, encoder only) and the backbone's SigLIP per frame.

Both take uint8 frames ``(B, T, 3, H, W)`` of any resolution, apply their own preprocessing and return
float32 tokens ``(B, N, C)``. A frozen encoder runs without gradients, stays in eval mode, computes in its
parameters' dtype with any enclosing autocast switched off (so that cached features do not depend on the
caller's precision) and has a :meth:`DemoVideoEncoder.cache_key` for the disk cache
(``framework/data/demo_cache.py``).
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from backbones.video.config import VideoEncoderConfig
from backbones.video.preprocess import FRAME_SAMPLING, VJEPA2_PREPROCESSING, preprocess_vjepa2
from framework.core.errors import InvalidInputError, warn_random_frozen

if TYPE_CHECKING:
    from transformers import VJEPA2Config

    from framework.core.backbone import Backbone

KEY_VERSION = 1  # bump when the encoding code changes the features for the same weights and config
INIT_SEED = 0  # random-init V-JEPA 2 weights are drawn from this seed: same config -> same weights

# V-JEPA 2 presets (fields of transformers' VJEPA2Config); frames_per_clip is set to num_frames.
_PREDICTOR_STUB = dict(  # built by VJEPA2Model, then dropped: keep it small
    pred_hidden_size=32, pred_num_hidden_layers=1, pred_num_attention_heads=2, num_pooler_layers=1
)
VJEPA2_PRESETS: dict[str, dict[str, Any]] = {
    "tiny": dict(hidden_size=64, num_hidden_layers=2, num_attention_heads=2, crop_size=32, **_PREDICTOR_STUB),
    "small": dict(
        hidden_size=192, num_hidden_layers=4, num_attention_heads=3, crop_size=64, **_PREDICTOR_STUB
    ),
    # facebook/vjepa2-vitl-fpc64-256: the VJEPA2Config defaults
    "vitl": dict(hidden_size=1024, num_hidden_layers=24, num_attention_heads=16, crop_size=256),
}  # every preset: patch_size 16, tubelet_size 2, mlp_ratio 4 (the VJEPA2Config defaults)
_VJEPA2_KEY_FIELDS = (
    "hidden_size",
    "num_hidden_layers",
    "num_attention_heads",
    "mlp_ratio",
    "patch_size",
    "tubelet_size",
    "crop_size",
    "in_chans",
    "layer_norm_eps",
    "qkv_bias",
    "hidden_act",
)
_SIGLIP_KEY_FIELDS = (
    "hidden_size",
    "intermediate_size",
    "num_hidden_layers",
    "num_attention_heads",
    "image_size",
    "patch_size",
    "num_channels",
    "hidden_act",
    "layer_norm_eps",
)


def weights_fingerprint(tensors: Mapping[str, torch.Tensor]) -> str:
    """sha256 over names, dtypes, shapes and raw bytes of tensors, in sorted name order.

    Args:
        tensors: A state dict (any devices; meta tensors are rejected).

    Returns:
        64-character hex digest.
    """
    digest = hashlib.sha256()
    for name in sorted(tensors):
        tensor = tensors[name].detach()
        if tensor.is_meta:
            raise ValueError(f"cannot fingerprint meta tensor {name!r}: materialize the weights first")
        digest.update(f"{name}|{tensor.dtype}|{tuple(tensor.shape)}|".encode())
        flat = tensor.to("cpu").contiguous().reshape(-1)
        digest.update(flat.view(torch.uint8).numpy().data)
    return digest.hexdigest()


class DemoVideoEncoder(nn.Module, ABC):
    """Encoder of a demo video into tokens.

    Attributes:
        num_frames: ``T`` frames expected per demo.
        image_size: Square side the frames are brought to.
        out_dim: ``C``, the token width.
        num_tokens: ``N`` tokens per demo.
        frozen: No gradients, eval mode kept, cacheable.
    """

    kind: str = ""

    def __init__(self, num_frames: int, image_size: int, out_dim: int, num_tokens: int, frozen: bool) -> None:
        super().__init__()
        self.num_frames = num_frames
        self.image_size = image_size
        self.out_dim = out_dim
        self.num_tokens = num_tokens
        self.frozen = frozen
        self._fingerprint: str | None = None

    # -- subclasses ----------------------------------------------------------------------------------------
    @abstractmethod
    def _encode(self, frames: torch.Tensor) -> torch.Tensor:
        """Preprocess and encode ``(B, T, 3, H, W)`` uint8 frames into ``(B, N, C)``."""

    @abstractmethod
    def encoder_module(self) -> nn.Module:
        """The network whose weights determine the features (fingerprinted by :meth:`cache_key`)."""

    @abstractmethod
    def key_fields(self) -> dict[str, Any]:
        """Everything besides the weights that determines the features (JSON-serializable)."""

    # -- nn.Module -----------------------------------------------------------------------------------------
    def train(self, mode: bool = True) -> DemoVideoEncoder:
        """Set train/eval mode; a frozen encoder always stays in eval mode."""
        super().train(mode and not self.frozen)
        return self

    def _apply(self, fn: Any, recurse: bool = True) -> DemoVideoEncoder:
        self._fingerprint = None  # .to(dtype) changes the bytes; recompute lazily
        return super()._apply(fn, recurse)

    def _load_from_state_dict(self, *args: Any, **kwargs: Any) -> None:
        self._fingerprint = None  # also runs when a parent module loads a state dict
        super()._load_from_state_dict(*args, **kwargs)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """Encode demos.

        Args:
            frames: ``(B, T, 3, H, W)`` uint8, ``T == num_frames``, any ``H, W`` (resized inside).

        Returns:
            ``(B, N, C)`` float32 tokens, ``N = num_tokens``, ``C = out_dim``.
        """
        if frames.ndim != 5 or frames.shape[1] != self.num_frames or frames.shape[2] != 3:
            raise ValueError(f"frames must be (B, T={self.num_frames}, 3, H, W), got {tuple(frames.shape)}")
        if frames.dtype != torch.uint8:
            raise ValueError(f"frames must be uint8, got {frames.dtype}")
        with self._context(frames.device):
            tokens = self._encode(frames)
        return tokens.float()

    def video_features(self, frames: torch.Tensor) -> torch.Tensor:
        """The video feature tokens ``(B, N, C)`` of ``frames`` (all of this encoder's output)."""
        return self(frames)

    def _context(self, device: torch.device) -> contextlib.ExitStack:
        stack = contextlib.ExitStack()
        if self.frozen:
            self.train(False)
            stack.enter_context(torch.no_grad())
        if device.type in ("cpu", "cuda", "xpu", "mps"):
            stack.enter_context(torch.autocast(device_type=device.type, enabled=False))
        return stack

    # -- cache key -----------------------------------------------------------------------------------------
    def weights_fingerprint(self) -> str:
        """sha256 of the encoder weights (memoized; reset by ``.to()`` and any ``load_state_dict``)."""
        if self._fingerprint is None:
            self._fingerprint = weights_fingerprint(self.encoder_module().state_dict())
        return self._fingerprint

    def cache_key(self) -> str:
        """Stable hex digest of everything that determines the features.

        Covers the kind, the dims/config, the preprocessing, the frame sampling, ``num_frames``,
        ``image_size``, the parameter dtype and the weights.

        Raises:
            InvalidInputError: The encoder is not frozen (its features change while training).
        """
        if not self.frozen:
            raise InvalidInputError(
                f"the {self.kind} demo encoder is trainable (frozen: false): its features cannot be cached"
            )
        dtypes = sorted({str(p.dtype) for p in self.encoder_module().parameters()})
        payload = {
            "version": KEY_VERSION,
            "kind": self.kind,
            "num_frames": self.num_frames,
            "image_size": self.image_size,
            "frame_sampling": FRAME_SAMPLING,
            "dtypes": dtypes,
            "config": self.key_fields(),
            "weights": self.weights_fingerprint(),
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


# ---------------------------------------------------------------------------------------------------------
# V-JEPA 2
# ---------------------------------------------------------------------------------------------------------
def vjepa2_config(config: VideoEncoderConfig) -> VJEPA2Config:
    """The transformers ``VJEPA2Config`` of an encoder config (preset or checkpoint, then overrides).

    ``frames_per_clip`` becomes ``num_frames``; ``image_size`` (if set) becomes ``crop_size`` (V-JEPA 2 has
    no learned position embedding: its 3-axis RoPE grid follows ``crop_size // patch_size``).
    """
    from transformers import VJEPA2Config

    if config.pretrained is not None:
        hf = VJEPA2Config.from_pretrained(_checkpoint_dir(config.pretrained), local_files_only=True)
    else:
        hf = VJEPA2Config(**VJEPA2_PRESETS[config.size])
    crop = config.image_size or hf.crop_size
    hf.crop_size = hf.image_size = crop
    hf.frames_per_clip = config.num_frames
    head_dim = hf.hidden_size // hf.num_attention_heads
    problems = []
    if crop % hf.patch_size:
        problems.append(f"image_size {crop} is not a multiple of patch_size {hf.patch_size}")
    if config.num_frames % hf.tubelet_size:
        problems.append(f"num_frames {config.num_frames} is not a multiple of tubelet_size {hf.tubelet_size}")
    if hf.hidden_size % hf.num_attention_heads or 2 * ((head_dim // 3) // 2) < 2:
        problems.append(
            f"hidden_size {hf.hidden_size} / {hf.num_attention_heads} heads: the head dim must be an integer "
            ">= 6 (3-axis RoPE)"
        )
    if problems:
        raise InvalidInputError("video encoder: " + "; ".join(problems))
    return hf


def _checkpoint_dir(path: str) -> Path:
    from backbones.hub import resolve_pretrained

    root = resolve_pretrained(path, "video encoder pretrained")
    weights = ("model.safetensors", "model.safetensors.index.json", "pytorch_model.bin")
    if not (root / "config.json").is_file() or not any((root / name).is_file() for name in weights):
        raise InvalidInputError(
            f"video encoder pretrained dir {root} must hold config.json and model.safetensors "
            "(the Hugging Face layout of facebook/vjepa2-vitl-fpc64-256)"
        )
    return root


class VJepa2Encoder(DemoVideoEncoder):
    """V-JEPA 2 encoder (``VJEPA2Model`` with ``skip_predictor=True``; the predictor is dropped).

    Tokens are ordered (time, height, width): ``N = (T / tubelet) * (S / patch)^2``, ``C = hidden_size``.

    Args:
        config: The encoder config (``kind`` "vjepa2").
    """

    kind = "vjepa2"

    def __init__(self, config: VideoEncoderConfig) -> None:
        from transformers import VJEPA2Model

        hf = vjepa2_config(config)
        if config.pretrained is not None:
            model, info = VJEPA2Model.from_pretrained(
                _checkpoint_dir(config.pretrained), config=hf, local_files_only=True, output_loading_info=True
            )
            missing = [k for k in info["missing_keys"] if not k.startswith("predictor.")]
            if missing or info["mismatched_keys"]:
                raise InvalidInputError(
                    f"video encoder pretrained dir {config.pretrained}: missing encoder weights "
                    f"{missing[:5]}, mismatched {info['mismatched_keys'][:5]}"
                )
        else:
            if config.frozen and config.size == "vitl":
                warn_random_frozen("V-JEPA 2 ViT-L demo encoder", "encoder_pretrained")
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(INIT_SEED)
                model = VJEPA2Model(hf)
        model.predictor = None  # encoder only: never run with skip_predictor=True
        grid = hf.crop_size // hf.patch_size
        super().__init__(
            num_frames=config.num_frames,
            image_size=hf.crop_size,
            out_dim=hf.hidden_size,
            num_tokens=(config.num_frames // hf.tubelet_size) * grid * grid,
            frozen=config.frozen,
        )
        self.model = model
        if self.frozen:
            self.model.requires_grad_(False)
            self.model.eval()

    def encoder_module(self) -> nn.Module:
        """``VJEPA2Model`` (encoder only)."""
        return self.model

    def key_fields(self) -> dict[str, Any]:
        """V-JEPA 2 dims and preprocessing."""
        hf = self.model.config
        return {
            **{name: getattr(hf, name) for name in _VJEPA2_KEY_FIELDS},
            "preprocessing": VJEPA2_PREPROCESSING,
        }

    def _encode(self, frames: torch.Tensor) -> torch.Tensor:
        pixels = preprocess_vjepa2(frames, self.image_size)
        return self.model(pixel_values_videos=pixels, skip_predictor=True).last_hidden_state


# ---------------------------------------------------------------------------------------------------------
# SigLIP per frame
# ---------------------------------------------------------------------------------------------------------
class SiglipFrameEncoder(DemoVideoEncoder):
    """The backbone's SigLIP tower applied to every frame; tokens are frame-major ``(t, patch)``.

    Frozen (default): a deep copy of the tower taken at build time, so the demo features (and the cache)
    stay valid while the backbone's own tower trains (``tune_visual=True``). Trainable: the backbone's
    tower itself is shared (not registered here, so it is not duplicated in state dicts); no cache.

    Args:
        config: The encoder config (``kind`` "siglip").
        backbone: The GR00T N1.5 backbone, with its pretrained weights already loaded.
    """

    kind = "siglip"
    frames_per_pass = 512  # frames through the tower at once (bounds activation memory)

    def __init__(self, config: VideoEncoderConfig, backbone: Backbone) -> None:
        tower = backbone.vision_tower()
        vc = tower.config
        size = config.image_size or backbone.image_size
        if size % vc.patch_size:
            raise InvalidInputError(f"video encoder: image_size {size} is not a multiple of {vc.patch_size}")
        patches = (size // vc.patch_size) ** 2
        super().__init__(
            num_frames=config.num_frames,
            image_size=size,
            out_dim=vc.hidden_size,
            num_tokens=config.num_frames * patches,
            frozen=config.frozen,
        )
        self._shared: tuple[nn.Module, ...] = ()
        if self.frozen:
            self.tower = copy.deepcopy(tower)
            self.tower.requires_grad_(False)
            self.tower.eval()
        else:
            self._shared = (tower,)

    def encoder_module(self) -> nn.Module:
        """The SigLIP vision tower (the frozen copy, or the backbone's own)."""
        return self.tower if self.frozen else self._shared[0]

    def key_fields(self) -> dict[str, Any]:
        """SigLIP dims and preprocessing."""
        vc = self.encoder_module().config
        return {
            **{name: getattr(vc, name) for name in _SIGLIP_KEY_FIELDS},
            "preprocessing": "bicubic antialias uint8 resize to image_size; (x/255 - 0.5) / 0.5",
        }

    def _encode(self, frames: torch.Tensor) -> torch.Tensor:
        from backbones.gr00t_n15.vlm import preprocess_images

        tower = self.encoder_module()
        dtype = next(tower.parameters()).dtype
        interpolate = self.image_size != tower.config.image_size
        flat = frames.flatten(0, 1)
        outputs = []
        for chunk in _chunks(flat, self.frames_per_pass):
            pixels = preprocess_images(chunk, self.image_size, dtype)
            outputs.append(tower(pixel_values=pixels, interpolate_pos_encoding=interpolate).last_hidden_state)
        tokens = torch.cat(outputs, dim=0)  # (B*T, P, C)
        return tokens.reshape(frames.shape[0], -1, tokens.shape[-1])


def _chunks(x: torch.Tensor, size: int) -> Iterator[torch.Tensor]:
    for start in range(0, x.shape[0], size):
        yield x[start : start + size]


def build_demo_encoder(config: VideoEncoderConfig, backbone: Backbone | None = None) -> DemoVideoEncoder:
    """Build the demo-video encoder of ``config``.

    Args:
        config: Which encoder, its preset / checkpoint, frames and resolution.
        backbone: The shared backbone (needed for ``siglip``; build it, and load its weights, first).

    Returns:
        The encoder (frozen by default: eval mode, no gradients).
    """
    if config.kind == "vjepa2":
        return VJepa2Encoder(config)
    if backbone is None:
        raise InvalidInputError("video encoder kind 'siglip' needs the backbone (its SigLIP tower)")
    if config.pretrained is not None:
        raise InvalidInputError(
            "video encoder: `pretrained` is for vjepa2; siglip uses the backbone's weights"
        )
    return SiglipFrameEncoder(config, backbone)
