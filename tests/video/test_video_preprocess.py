"""V-JEPA 2 preprocessing against transformers' VJEPA2VideoProcessor defaults, and frame sampling.

``VJEPA2VideoProcessor`` needs torchvision (not installed: it cannot run here). The expected geometry
below is read from its source (transformers 4.57.6): shortest edge ``int(crop * 256 / 224)``, long edge
``int(short * long / short_in)``, center-crop corner ``int((size - crop) / 2)``, ImageNet mean/std.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from PIL import Image
from transformers.image_utils import IMAGENET_DEFAULT_MEAN, IMAGENET_DEFAULT_STD

from backbones.video.preprocess import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    preprocess_vjepa2,
    vjepa2_resize_size,
)

MEAN = np.array(IMAGENET_DEFAULT_MEAN, dtype=np.float32)[:, None, None]
STD = np.array(IMAGENET_DEFAULT_STD, dtype=np.float32)[:, None, None]


def _smooth_frames(t: int, h: int, w: int, seed: int = 0) -> torch.Tensor:
    """(1, T, 3, H, W) uint8 with structure at several scales (not pure noise)."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(t, 3, 12, 16, generator=g) * 255
    base = F.interpolate(coarse, size=(h, w), mode="bicubic", align_corners=False)
    noise = torch.rand(t, 3, h, w, generator=g) * 40 - 20
    return (base + noise).clamp(0, 255).round().to(torch.uint8)[None]


def test_constants_are_transformers_imagenet_defaults():
    assert tuple(IMAGENET_DEFAULT_MEAN) == IMAGENET_MEAN
    assert tuple(IMAGENET_DEFAULT_STD) == IMAGENET_STD


@pytest.mark.parametrize(
    ("h", "w", "crop", "expected"),
    [(300, 400, 256, (292, 389)), (400, 300, 256, (389, 292)), (256, 256, 256, (292, 292)),
     (128, 128, 32, (36, 36)), (120, 160, 64, (73, 97))],
)  # fmt: skip
def test_resize_size_matches_processor_rule(h, w, crop, expected):
    assert vjepa2_resize_size(h, w, crop) == expected


def test_crop_and_normalize_exact_when_no_resize_is_needed():
    frames = _smooth_frames(2, 292, 292)  # already at the shortest-edge size: the processor skips resize
    out = preprocess_vjepa2(frames, 256)
    ref = frames[0].numpy().astype(np.float32)[:, :, 18 : 18 + 256, 18 : 18 + 256]
    ref = (ref - MEAN * 255.0) / (STD * 255.0)
    assert out.shape == (1, 2, 3, 256, 256) and out.dtype == torch.float32
    np.testing.assert_allclose(out[0].numpy(), ref, atol=1e-6, rtol=0)


def test_uint8_resize_is_torchvision_native_kernel_and_close_to_pil():
    frames = _smooth_frames(3, 300, 400, seed=1)
    out = preprocess_vjepa2(frames, 256)[0].numpy()
    # de-normalize back to the uint8 levels after the crop
    levels = out * (STD * 255.0) + MEAN * 255.0
    np.testing.assert_allclose(levels, np.round(levels), atol=1e-3)  # the processor resizes to uint8
    native = F.interpolate(frames[0], size=(292, 389), mode="bilinear", align_corners=False, antialias=True)
    native = native[:, :, 18 : 18 + 256, 66 : 66 + 256].float().numpy()
    if torch.backends.cpu.get_cpu_capability() in ("AVX2", "AVX512"):
        np.testing.assert_array_equal(np.round(levels), native)
    pil = np.stack(
        [np.asarray(Image.fromarray(f.permute(1, 2, 0).numpy()).resize((389, 292), Image.BILINEAR))
         for f in frames[0]]
    ).transpose(0, 3, 1, 2)[:, :, 18 : 18 + 256, 66 : 66 + 256].astype(np.float32)  # fmt: skip
    diff = np.abs(np.round(levels) - pil)
    assert diff.max() <= 1 and diff.mean() < 0.1


def test_wrong_crop_or_channel_order_is_detected():
    frames = _smooth_frames(1, 292, 292, seed=2)
    out = preprocess_vjepa2(frames, 256)[0, 0].numpy()
    swapped = (frames[0, 0].numpy()[::-1, 19 : 19 + 256, 18 : 18 + 256] - MEAN * 255.0) / (STD * 255.0)
    assert np.abs(out - swapped).max() > 0.1
