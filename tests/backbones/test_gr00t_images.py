"""GR00T N1.5 image preprocessing against an independent antialiased-bicubic resize (the official one)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from backbones.gr00t_n15.vlm import preprocess_images


def _cubic(x: float, a: float = -0.5) -> float:
    """Keys' cubic convolution kernel with a = -0.5 (PIL's and torchvision's antialiased bicubic)."""
    x = abs(x)
    if x < 1:
        return ((a + 2) * x - (a + 3)) * x * x + 1
    if x < 2:
        return (((x - 5) * x + 8) * x - 4) * a
    return 0.0


def _resize_weights(n_in: int, n_out: int) -> np.ndarray:
    """``(n_out, n_in)`` antialiased bicubic weights: the kernel stretched by the downscale factor."""
    scale = n_in / n_out
    stretch = max(scale, 1.0)
    weights = np.zeros((n_out, n_in))
    for i in range(n_out):
        center = (i + 0.5) * scale
        lo, hi = max(int(center - 2 * stretch + 0.5), 0), min(int(center + 2 * stretch + 0.5), n_in)
        for j in range(lo, hi):
            weights[i, j] = _cubic((j - center + 0.5) / stretch)
        weights[i] /= weights[i].sum()
    return weights


def _official(image: torch.Tensor, size: int) -> torch.Tensor:
    """The official processor's steps: bicubic antialiased resize to a uint8 image, /255, mean = std = 0.5."""
    _, h, w = image.shape
    pixels = image.numpy().astype(np.float64)
    resized = _resize_weights(h, size) @ pixels @ _resize_weights(w, size).T
    levels = np.clip(np.round(resized), 0, 255)
    return torch.from_numpy((levels / 255.0 - 0.5) / 0.5).float()


@pytest.mark.parametrize("hw", [(300, 260), (100, 120), (224, 300)], ids=["down", "up", "mixed"])
def test_non_224_images_match_the_official_processor(hw):
    gen = torch.Generator().manual_seed(0)
    images = torch.randint(0, 256, (2, 3, *hw), dtype=torch.uint8, generator=gen)
    ours = preprocess_images(images, 224, torch.float32)
    expected = torch.stack([_official(image, 224) for image in images])
    step = 2.0 / 255.0  # one uint8 level after normalization
    diff = (ours - expected).abs()
    # Equal up to a rounding tie flipped by float32 vs float64 arithmetic.
    assert diff.max().item() <= step + 1e-6
    assert (diff > 1e-6).float().mean().item() < 1e-3


def test_224_images_are_not_resized():
    images = torch.tensor([0, 1, 128, 255], dtype=torch.uint8).repeat(224 * 56).reshape(1, 1, 224, 224)
    ours = preprocess_images(images.expand(1, 3, 224, 224), 224, torch.float32)
    torch.testing.assert_close(ours, (images.expand(1, 3, 224, 224).float() / 255.0 - 0.5) / 0.5)
