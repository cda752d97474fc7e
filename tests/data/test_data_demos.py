"""The one demo processor: frame indices, resizing, cameras, and one answer for videos and datasets."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from framework.core.errors import InvalidInputError
from framework.core.method import DataRequirements, DemoFramePair, DemoVideo
from framework.data.demos import DemoProcessor, resize_frames, uniform_frame_indices
from framework.data.lerobot_v3 import LeRobotV3Dataset


def test_uniform_indices_include_both_ends_and_round_half_to_even() -> None:
    assert uniform_frame_indices(5, 8).tolist() == [0, 1, 1, 2, 2, 3, 3, 4]  # linspace 0, 0.571, 1.143, ...
    assert uniform_frame_indices(10, 4).tolist() == [0, 3, 6, 9]
    assert uniform_frame_indices(1, 3).tolist() == [0, 0, 0]
    assert uniform_frame_indices(3, 2).tolist() == [0, 2]
    assert uniform_frame_indices(100, 64).dtype == np.int64
    with pytest.raises(ValueError, match="length >= 1"):
        uniform_frame_indices(0, 4)


def test_a_method_s_requirements_pick_the_mode() -> None:
    video = DataRequirements(demo=DemoVideo(num_frames=6, image_size=32, camera="cam"))
    assert DemoProcessor.for_method(video) == DemoProcessor("uniform", 6, 32, "cam")
    pair = DataRequirements(demo_pair=DemoFramePair(interval=3, image_size=16))
    assert DemoProcessor.for_method(pair) == DemoProcessor("all", None, 16, None)
    both = DataRequirements(demo=DemoVideo(num_frames=2), demo_pair=DemoFramePair(interval=3))
    assert DemoProcessor.for_method(both).mode == "uniform"  # the video wins
    assert not DemoProcessor.for_method(DataRequirements()).needs_demo
    with pytest.raises(ValueError, match="num_frames >= 1"):
        DemoProcessor("uniform", 0)
    with pytest.raises(ValueError, match="demo mode"):
        DemoProcessor("every")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="no demo"):
        DemoProcessor().frame_indices(4)


def test_video_and_dataset_give_the_same_frames(fixture_path) -> None:
    ds = LeRobotV3Dataset(fixture_path)
    camera = ds.camera_keys[0]
    length = ds.episode(1).length
    video = ds.read_frames(camera, 1, np.arange(length))
    for processor in (
        DemoProcessor("uniform", 7, 32),
        DemoProcessor("uniform", length + 5),
        DemoProcessor("all"),
    ):
        from_dataset = processor.from_dataset(ds, 1, camera)
        assert torch.equal(from_dataset, processor.from_video(video))
    picks = np.round(np.linspace(0, length - 1, 7)).astype(int)
    expected = resize_frames(video[picks], 32)
    assert torch.equal(DemoProcessor("uniform", 7, 32).from_dataset(ds, 1, camera), expected)
    assert DemoProcessor("all", image_size=16).from_video(video).shape == (length, 3, 16, 16)


def test_resize_matches_pil_bilinear() -> None:
    from PIL import Image

    frames = np.random.default_rng(0).integers(0, 256, (2, 48, 64, 3), dtype=np.uint8)
    out = resize_frames(frames, (24, 32))
    assert out.shape == (2, 3, 24, 32) and out.dtype == torch.uint8
    for frame, resized in zip(frames, out, strict=True):
        pil = np.asarray(Image.fromarray(frame).resize((32, 24), Image.BILINEAR)).astype(int)
        assert np.abs(resized.permute(1, 2, 0).numpy().astype(int) - pil).max() <= 1
    assert torch.equal(resize_frames(frames, None), torch.from_numpy(frames).permute(0, 3, 1, 2))


def test_camera_is_the_request_s_or_the_default_or_the_first(fixture_path) -> None:
    ds = LeRobotV3Dataset(fixture_path)
    first, *rest = ds.camera_keys
    assert DemoProcessor("uniform", 2).camera_of(ds) == first
    if rest:
        assert DemoProcessor("uniform", 2).camera_of(ds, default=rest[0]) == rest[0]
        assert DemoProcessor("uniform", 2, camera=rest[0]).camera_of(ds, default=first) == rest[0]
    with pytest.raises(InvalidInputError, match=r"no demo camera 'observation\.images\.nope'.*cameras: "):
        DemoProcessor("uniform", 2, camera="observation.images.nope").camera_of(ds)
