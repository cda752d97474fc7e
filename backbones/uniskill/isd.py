"""UniSkill's Inverse Skill Dynamics (ISD): frames ``I_t`` and ``I_{t+k}`` -> a 64-d skill vector.

Re-implemented from the description of the official ``dynamics/idm.py`` (class ``IDM``) in
``shared/reference/methods.md`` section 2; the choices the description leaves open are listed in
``backbones/uniskill/README.md``. Per frame, an RGB ResNet trunk (7x7x512, upsampled 2x to 14x14) and
the normalised depth map of a frozen Depth Anything model (16x16 patches, 196 tokens) are fused into
196 tokens of width ``hidden_dim``. Spatio-temporal blocks (spatial attention per frame, causal temporal
attention per position, MLP) mix the two frames; the last frame's tokens, averaged, give the skill.
"""

from __future__ import annotations

import logging
import pickle
from pathlib import Path

import torch
import torch.nn.functional as F
from safetensors import SafetensorError
from safetensors.torch import load_file
from torch import nn

from backbones.hub import resolve_pretrained
from backbones.uniskill.config import ISDConfig
from backbones.weights import LoadReport
from framework.core.errors import InvalidInputError, warn_random_frozen

log = logging.getLogger(__name__)

INIT_SEED = 0  # random-init weights are drawn from this seed: same config -> same weights
IMAGENET_MEAN = (0.485, 0.456, 0.406)  # RGB trunk and depth model input normalisation
IMAGENET_STD = (0.229, 0.224, 0.225)
DEPTH_PATCH = 16  # depth patch side in pixels at idm_resolution (16x16 = 256 values per token)
MLP_RATIO = 4  # MLP hidden width / hidden_dim in every block
WEIGHT_SUFFIXES = (".pt", ".pth", ".safetensors")
KEY_PREFIXES_STRIPPED = ("module.",)  # DistributedDataParallel / accelerate wrapper prefix
NESTED_STATE_KEYS = ("state_dict", "model", "idm")  # training checkpoints that wrap the state dict


def _model_dir(value: str, field: str) -> str:
    """The local HF model directory of a path or Hub id (:func:`backbones.hub.resolve_pretrained`).

    Raises:
        InvalidInputError: Naming ``field``: not found, not cached, or no ``config.json`` there.
    """
    path = resolve_pretrained(value, field)
    if not (Path(path) / "config.json").is_file():
        raise InvalidInputError(
            f"ISD {field}: {path} is not a local Hugging Face model directory (expected {path}/config.json "
            "and its weights; nothing is downloaded)"
        )
    return str(path)


def _resnet_config(size: str):
    from transformers import ResNetConfig

    if size == "full":  # ResNet-18 (microsoft/resnet-18): basic blocks, 2-2-2-2, widths 64..512
        return ResNetConfig(
            embedding_size=64, hidden_sizes=[64, 128, 256, 512], depths=[2, 2, 2, 2], layer_type="basic"
        )
    return ResNetConfig(
        embedding_size=16, hidden_sizes=[16, 32, 64, 128], depths=[1, 1, 1, 1], layer_type="basic"
    )


def _depth_config(size: str):
    from transformers import DepthAnythingConfig, Dinov2Config

    if size == "full":  # depth-anything/Depth-Anything-V2-Small-hf (DINOv2-S/14 backbone, DPT head)
        backbone = Dinov2Config(
            hidden_size=384,
            num_hidden_layers=12,
            num_attention_heads=6,
            intermediate_size=1536,
            patch_size=14,
            image_size=518,
            out_indices=[3, 6, 9, 12],
            reshape_hidden_states=False,
        )
        head = dict(
            reassemble_hidden_size=384,
            neck_hidden_sizes=[48, 96, 192, 384],
            fusion_hidden_size=64,
            head_hidden_size=32,
        )
    else:
        backbone = Dinov2Config(
            hidden_size=32,
            num_hidden_layers=4,
            num_attention_heads=2,
            intermediate_size=64,
            patch_size=14,
            image_size=56,
            out_indices=[1, 2, 3, 4],
            reshape_hidden_states=False,
        )
        head = dict(
            reassemble_hidden_size=32,
            neck_hidden_sizes=[8, 16, 16, 32],
            fusion_hidden_size=16,
            head_hidden_size=8,
        )
    return DepthAnythingConfig(
        backbone_config=backbone, reassemble_factors=[4, 2, 1, 0.5], depth_estimation_type="relative", **head
    )


class STBlock(nn.Module):
    """One pre-LN spatio-temporal block: spatial attention, causal temporal attention, MLP.

    Args:
        dim: Token width.
        num_heads: Attention heads (``dim`` must be divisible by it).
    """

    def __init__(self, dim: int, num_heads: int) -> None:
        super().__init__()
        self.spatial_norm = nn.LayerNorm(dim)
        self.spatial_attn = nn.MultiheadAttention(dim, num_heads, batch_first=True)
        self.temporal_norm = nn.LayerNorm(dim)
        self.temporal_attn = nn.MultiheadAttention(dim, num_heads, batch_first=True)
        self.mlp_norm = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(nn.Linear(dim, MLP_RATIO * dim), nn.GELU(), nn.Linear(MLP_RATIO * dim, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Mix tokens within each frame, then across frames (causally), then per token.

        Args:
            x: ``(B, T, N, C)`` tokens of T frames with N spatial positions each.

        Returns:
            ``(B, T, N, C)``.
        """
        b, t, n, c = x.shape
        s = self.spatial_norm(x).reshape(b * t, n, c)
        x = x + self.spatial_attn(s, s, s, need_weights=False)[0].reshape(b, t, n, c)
        h = self.temporal_norm(x).permute(0, 2, 1, 3).reshape(b * n, t, c)
        causal = torch.ones(t, t, dtype=torch.bool, device=x.device).triu(1)  # True = masked (future)
        h = self.temporal_attn(h, h, h, attn_mask=causal, need_weights=False)[0]
        x = x + h.reshape(b, n, t, c).permute(0, 2, 1, 3)
        return x + self.mlp(self.mlp_norm(x))


class InverseSkillDynamics(nn.Module):
    """UniSkill's ISD: two uint8 frames -> skill ``(B, skill_dim)``.

    Random-init weights come from :data:`INIT_SEED`. The depth model is always frozen and in eval mode
    (as in UniSkill's training); with ``config.frozen`` the whole module is, :meth:`train` keeps it in eval
    mode and :meth:`forward` runs without gradients.

    Args:
        config: Sizes, weights paths and freezing. ``config.pretrained`` is *not* read here (see
            :func:`build_isd`); ``rgb_pretrained`` / ``depth_pretrained`` load the trunks from local HF dirs.
    """

    def __init__(self, config: ISDConfig) -> None:
        super().__init__()
        from transformers import DepthAnythingForDepthEstimation, ResNetModel

        self.config = config
        dims = config.resolved()
        self.num_layers, self.num_heads = dims["num_layers"], dims["num_heads"]
        self.hidden_dim, self.skill_dim, self.out_dim = dims["hidden_dim"], dims["skill_dim"], dims["out_dim"]
        self.resolution, self.depth_resolution = dims["idm_resolution"], dims["depth_resolution"]
        self.grid = self.resolution // DEPTH_PATCH  # 14 at 224: tokens per side
        self.num_tokens = self.grid**2  # 196 at 224
        hid = self.hidden_dim
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(INIT_SEED)
            if config.rgb_pretrained:
                self.rgb = ResNetModel.from_pretrained(
                    _model_dir(config.rgb_pretrained, "rgb_pretrained"), local_files_only=True
                )
            else:
                self.rgb = ResNetModel(_resnet_config(config.size))
            if config.depth_pretrained:
                self.depth_model = DepthAnythingForDepthEstimation.from_pretrained(
                    _model_dir(config.depth_pretrained, "depth_pretrained"), local_files_only=True
                )
            else:
                self.depth_model = DepthAnythingForDepthEstimation(_depth_config(config.size))
            self.rgb_dim = self.rgb.config.hidden_sizes[-1]  # 512 for ResNet-18
            self.depth_embed = nn.Sequential(
                nn.LayerNorm(DEPTH_PATCH**2), nn.Linear(DEPTH_PATCH**2, hid), nn.LayerNorm(hid)
            )
            self.fuse = nn.Sequential(
                nn.LayerNorm(hid + self.rgb_dim), nn.Linear(hid + self.rgb_dim, hid), nn.LayerNorm(hid)
            )
            self.spatial_pos = nn.Parameter(torch.randn(1, 1, self.num_tokens, hid) * 0.02)
            self.temporal_pos = nn.Parameter(torch.randn(1, 2, 1, hid) * 0.02)
            self.blocks = nn.ModuleList(STBlock(hid, self.num_heads) for _ in range(self.num_layers))
            self.skill_head = nn.Sequential(
                nn.Linear(hid, hid), nn.LayerNorm(hid), nn.Linear(hid, self.skill_dim)
            )
            self.token_head = nn.Sequential(
                nn.LayerNorm(self.skill_dim), nn.Linear(self.skill_dim, self.out_dim)
            )
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.depth_model.requires_grad_(False)
        if config.frozen:
            self.requires_grad_(False)
        self.train(False)

    def train(self, mode: bool = True) -> InverseSkillDynamics:
        """Set training mode; a frozen ISD stays in eval mode and the depth model always does.

        Args:
            mode: Requested mode.

        Returns:
            ``self``.
        """
        super().train(mode and not self.config.frozen)
        self.depth_model.train(False)
        return self

    def _to_unit(self, frames: torch.Tensor, name: str) -> torch.Tensor:
        if frames.dtype != torch.uint8 or frames.ndim != 4 or frames.shape[1] != 3:
            raise InvalidInputError(
                f"{name} must be uint8 (B, 3, H, W), got {frames.dtype} {tuple(frames.shape)}"
            )
        x = frames.to(self.mean.device, torch.float32) / 255.0
        size = (self.resolution, self.resolution)
        return F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True).clamp(0, 1)

    @torch.no_grad()
    def depth(self, images: torch.Tensor) -> torch.Tensor:
        """Per-image min-max normalised relative depth at ``idm_resolution``.

        Args:
            images: ``(B, 3, R, R)`` float in [0, 1], ``R = idm_resolution``.

        Returns:
            ``(B, 1, R, R)`` float in [0, 1].
        """
        x = F.interpolate(images, size=(self.depth_resolution,) * 2, mode="bicubic", align_corners=False)
        x = (x.clamp(0, 1) - self.mean) / self.std
        d = self.depth_model(pixel_values=x.to(self.rgb.dtype)).predicted_depth.float().unsqueeze(1)
        lo = d.amin(dim=(2, 3), keepdim=True)
        hi = d.amax(dim=(2, 3), keepdim=True)
        d = (d - lo) / (hi - lo).clamp_min(1e-6)
        return F.interpolate(d, size=(self.resolution,) * 2, mode="bilinear", align_corners=False)

    def frame_tokens(self, images: torch.Tensor) -> torch.Tensor:
        """Fused RGB + depth tokens of single frames.

        Args:
            images: ``(B, 3, R, R)`` float in [0, 1].

        Returns:
            ``(B, N, hidden_dim)`` with ``N = (R / 16)^2`` (196 at 224).
        """
        b, g, p = images.shape[0], self.grid, DEPTH_PATCH
        depth = self.depth(images)  # (B, 1, R, R)
        patches = depth.reshape(b, 1, g, p, g, p).permute(0, 2, 4, 1, 3, 5).reshape(b, g * g, p * p)
        depth_tok = self.depth_embed(patches)  # (B, N, hid)
        rgb = self.rgb(pixel_values=((images - self.mean) / self.std).to(self.rgb.dtype)).last_hidden_state
        rgb = F.interpolate(rgb.float(), size=(g, g), mode="bilinear", align_corners=False)  # 7x7 -> 14x14
        rgb_tok = rgb.flatten(2).transpose(1, 2)  # (B, N, 512)
        return self.fuse(torch.cat([depth_tok, rgb_tok.to(depth_tok.dtype)], dim=-1))

    def _forward(self, frame_t: torch.Tensor, frame_tk: torch.Tensor) -> torch.Tensor:
        b = frame_t.shape[0]
        if frame_tk.shape[0] != b:
            raise InvalidInputError(f"frame_t and frame_tk batch sizes differ: {b} vs {frame_tk.shape[0]}")
        images = torch.cat([self._to_unit(frame_t, "frame_t"), self._to_unit(frame_tk, "frame_tk")])
        tokens = self.frame_tokens(images).reshape(2, b, self.num_tokens, self.hidden_dim).transpose(0, 1)
        x = tokens + self.spatial_pos + self.temporal_pos  # (B, 2, N, hid)
        for block in self.blocks:
            x = block(x)
        pooled = x[:, -1].mean(dim=1)  # tokens of the last frame, averaged (no final norm, as official)
        return self.skill_head(pooled)

    def forward(self, frame_t: torch.Tensor, frame_tk: torch.Tensor) -> torch.Tensor:
        """Skill of the transition from ``frame_t`` to ``frame_tk``.

        Args:
            frame_t: ``(B, 3, H, W)`` uint8, the frame at step t (any H, W; resized to ``idm_resolution``).
            frame_tk: ``(B, 3, H, W)`` uint8, the frame at step t + k.

        Returns:
            ``(B, skill_dim)`` float32 skill.

        Raises:
            InvalidInputError: On a non-uint8 or wrongly shaped frame, or differing batch sizes.
        """
        if self.config.frozen:
            with torch.no_grad():
                return self._forward(frame_t, frame_tk).float()
        return self._forward(frame_t, frame_tk).float()

    def skill_token(self, skill: torch.Tensor) -> torch.Tensor:
        """FSD conditioning token of a skill (used only when training with the FSD).

        Args:
            skill: ``(B, skill_dim)``.

        Returns:
            ``(B, 1, out_dim)``.
        """
        return self.token_head(skill).unsqueeze(1)


def read_isd_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """Read a state dict from a local ``.pt``/``.pth`` (``torch.save``) or ``.safetensors`` file.

    A ``.pt``/``.pth`` holding a training checkpoint is unwrapped at one of :data:`NESTED_STATE_KEYS`;
    :data:`KEY_PREFIXES_STRIPPED` are removed from key names. Pickles load with ``weights_only=True``.

    Args:
        path: The weights file.

    Returns:
        Key -> tensor.

    Raises:
        InvalidInputError: When the file is absent, has another suffix, cannot be read, or does not hold a
            mapping of names to tensors. The message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise InvalidInputError(f"ISD weights file {path} does not exist")
    if path.suffix not in WEIGHT_SUFFIXES:
        raise InvalidInputError(f"ISD weights file {path}: expected one of {', '.join(WEIGHT_SUFFIXES)}")
    try:
        if path.suffix == ".safetensors":
            data = load_file(str(path), device="cpu")
        else:
            data = torch.load(path, map_location="cpu", weights_only=True)
    except (SafetensorError, pickle.UnpicklingError, OSError, RuntimeError, EOFError, ValueError) as err:
        raise InvalidInputError(f"ISD weights file {path} cannot be read: {err}") from err
    if isinstance(data, dict):
        for key in NESTED_STATE_KEYS:
            if isinstance(data.get(key), dict):
                data = data[key]
                break
    if (
        not isinstance(data, dict)
        or not data
        or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in data.items())
    ):
        raise InvalidInputError(f"ISD weights file {path} does not hold a state dict (name -> tensor)")
    out = {}
    for key, value in data.items():
        for prefix in KEY_PREFIXES_STRIPPED:
            key = key.removeprefix(prefix)
        out[key] = value
    return out


def load_isd_weights(model: InverseSkillDynamics, path: str | Path) -> LoadReport:
    """Copy the tensors of a local weights file into ``model`` (non-strict) and report what matched.

    Keys map by identity onto this module's names, or, for a file in the official ``IDM`` layout
    (``visual_encoder.*``, ``transformer.layers.*``, ...), through :mod:`backbones.uniskill.official`.
    Tensors with another shape are skipped and reported; ``requires_grad`` is kept.

    Args:
        model: The ISD to fill.
        path: A ``.pt``/``.pth``/``.safetensors`` file, or ``owner/name/file`` of a cached Hub repository
            (:func:`backbones.hub.resolve_pretrained`).

    Returns:
        The :class:`LoadReport`.

    Raises:
        InvalidInputError: On an unreadable or malformed file (see :func:`read_isd_state_dict`).
    """
    from backbones.uniskill import official

    state = read_isd_state_dict(resolve_pretrained(path, "ISD weights"))
    if official.is_official_state_dict(state):
        state = official.convert_official_state_dict(state, model)
    own = model.state_dict()
    mismatched = [
        f"{k}: file {tuple(v.shape)} vs model {tuple(own[k].shape)}"
        for k, v in state.items()
        if k in own and v.shape != own[k].shape
    ]
    usable = {k: v for k, v in state.items() if k in own and v.shape == own[k].shape}
    model.load_state_dict(usable, strict=False)
    return LoadReport(
        missing=sorted(k for k in own if k not in state),
        unexpected=sorted(k for k in state if k not in own),
        loaded=len(usable),
        mismatched=sorted(mismatched),
    )


def build_isd(config: ISDConfig) -> InverseSkillDynamics:
    """Build the ISD and, with ``config.pretrained``, load its weights file.

    Args:
        config: The ISD config.

    Returns:
        The module (frozen and in eval mode when ``config.frozen``).

    Raises:
        InvalidInputError: When the weights file is unreadable, or leaves ISD tensors outside the depth
            model missing or mis-shaped (a half-loaded skill extractor gives meaningless skills). Depth
            model keys may be absent from the file only with ``depth_pretrained`` set (the official
            ``idm.pth`` has none; without it the depth model would be random); unexpected keys are logged.
            A ``full`` ISD built frozen without weights, or without depth weights, warns
            (:class:`~framework.core.errors.RandomFrozenWeightsWarning`).
    """
    model = InverseSkillDynamics(config)
    depth_loaded = config.depth_pretrained is not None
    if config.pretrained:
        report = load_isd_weights(model, config.pretrained)
        missing = [k for k in report.missing if not k.startswith("depth_model.")]
        if missing or report.mismatched:
            raise InvalidInputError(f"ISD weights file {config.pretrained} does not fit the ISD: {report}")
        depth_in_file = not any(k.startswith("depth_model.") for k in report.missing)
        if not depth_in_file and not depth_loaded:
            raise InvalidInputError(
                f"ISD weights file {config.pretrained} holds no depth-model weights (the official idm.pth "
                "takes depth maps as input and has none): set depth_pretrained to a local "
                "Depth-Anything-V2-Small-hf directory, or the ISD would see the depth of a random network"
            )
        depth_loaded = depth_loaded or depth_in_file
        if report.unexpected:
            log.warning("ISD weights file %s: %s", config.pretrained, report)
    if config.size == "full":
        if config.frozen and not config.pretrained:
            warn_random_frozen("UniSkill ISD (full)", "isd_pretrained")
        elif not depth_loaded:  # e.g. `dcvla pretrain uniskill-isd` without --depth-pretrained
            warn_random_frozen("Depth-Anything-V2-Small depth model of the ISD", "depth_pretrained")
    return model
