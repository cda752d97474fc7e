"""Frame sampling and V-JEPA 2's own image preprocessing, in plain torch (no torchvision).

:func:`preprocess_vjepa2` re-implements the defaults of transformers' ``VJEPA2VideoProcessor``
(4.57.6; that class needs torchvision, which dcvla does not install):

1. resize so that the shortest edge is ``int(crop_size * 256 / 224)`` (292 at 256) and the long edge
   ``int(short * long / short_in)``, bilinear with antialiasing. The processor resizes the uint8 frames
   and gets uint8 back, through torchvision's two paths, reproduced here: on an AVX2/AVX512 CPU torch's
   native uint8 kernel, elsewhere float32 interpolation rounded half to even;
2. center crop ``crop_size`` with the top-left corner at ``int((size - crop) / 2)``;
3. rescale by 1/255 and normalize with the ImageNet mean/std, fused as the processor does:
   ``(x - 255 * mean) / (255 * std)`` in float32.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)  # transformers.image_utils.IMAGENET_DEFAULT_MEAN
IMAGENET_STD = (0.229, 0.224, 0.225)  # transformers.image_utils.IMAGENET_DEFAULT_STD
RESIZE_RATIO = 256 / 224  # shortest edge = int(crop_size * 256 / 224)

# the demo frame sampling rule (framework.data.demos.uniform_frame_indices; part of the cache keys)
FRAME_SAMPLING = "round(linspace(0, L - 1, T))"
VJEPA2_PREPROCESSING = (
    "shortest_edge=int(crop*256/224) bilinear antialias round-to-uint8; center_crop int((s-c)/2); "
    f"(x-255*mean)/(255*std) mean={IMAGENET_MEAN} std={IMAGENET_STD}"
)


def vjepa2_resize_size(height: int, width: int, crop_size: int) -> tuple[int, int]:
    """Size after the processor's shortest-edge resize.

    Args:
        height: Input height.
        width: Input width.
        crop_size: The model's crop size.

    Returns:
        ``(new_height, new_width)``.
    """
    short_target = int(crop_size * RESIZE_RATIO)
    short, long = (width, height) if width <= height else (height, width)
    new_long = int(short_target * long / short)
    return (new_long, short_target) if width <= height else (short_target, new_long)


def _native_uint8_resize(device: torch.device) -> bool:
    """Torchvision's rule: native uint8 bilinear only on CPUs with AVX2 / AVX512."""
    return device.type == "cpu" and torch.backends.cpu.get_cpu_capability() in ("AVX2", "AVX512")


def _resize_uint8(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bilinear antialiased resize of ``(N, 3, H, W)`` uint8 to uint8, as torchvision's ``resize``."""
    if _native_uint8_resize(x.device):
        return F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)
    y = F.interpolate(x.to(torch.float32), size=size, mode="bilinear", align_corners=False, antialias=True)
    return y.round_().clamp_(0, 255).to(torch.uint8)


def preprocess_vjepa2(frames: torch.Tensor, crop_size: int) -> torch.Tensor:
    """uint8 video frames to V-JEPA 2 input (``pixel_values_videos``).

    Args:
        frames: ``(B, T, 3, H, W)`` uint8.
        crop_size: Output side ``S``.

    Returns:
        ``(B, T, 3, S, S)`` float32, normalized with the ImageNet mean/std.
    """
    if frames.ndim != 5 or frames.shape[2] != 3:
        raise ValueError(f"frames must be (B, T, 3, H, W), got {tuple(frames.shape)}")
    batch, steps, _, height, width = frames.shape
    x = frames.reshape(batch * steps, 3, height, width)
    new_h, new_w = vjepa2_resize_size(height, width, crop_size)
    if (new_h, new_w) != (height, width):
        x = _resize_uint8(x, (new_h, new_w))
    x = x.to(torch.float32)
    top, left = int((new_h - crop_size) / 2.0), int((new_w - crop_size) / 2.0)
    x = x[:, :, top : top + crop_size, left : left + crop_size]
    mean = torch.tensor(IMAGENET_MEAN, dtype=torch.float32, device=x.device) * 255.0
    std = torch.tensor(IMAGENET_STD, dtype=torch.float32, device=x.device) * 255.0
    x = (x - mean[:, None, None]) / std[:, None, None]
    return x.reshape(batch, steps, 3, crop_size, crop_size)
