"""Request validation against a served policy's contract (no model needed)."""

from __future__ import annotations

import numpy as np
import pytest

from framework.serving.frames import fit_image
from framework.serving.requests import ResetRequest, StepRequest, parse_request
from framework.serving.spec import ProtocolError, ServingSpec

CAMS = ("observation.images.front", "observation.images.wrist")


def _spec(**changes: object) -> ServingSpec:
    fields = dict(
        run="r",
        method="m",
        checkpoint="c",
        step=1,
        action_horizon=16,
        action_dim=7,
        state_dim=8,
        cameras=CAMS,
        image_size=(32, 48),
        demo_mode="uniform",
        demo_num_frames=4,
        demo_image_size=24,
    )
    return ServingSpec(**{**fields, **changes})


def _images(size: tuple[int, int] = (32, 48)) -> dict[str, np.ndarray]:
    return {
        "front": np.zeros((*size, 3), np.uint8),
        "observation.images.wrist": np.ones((*size, 3), np.uint8),
    }


def _step(**changes: object) -> dict:
    return {"images": _images(), "state": np.zeros(8), **changes}


def test_step_images_come_in_training_camera_order() -> None:
    request = parse_request(_step(executed=np.int64(8)), _spec())
    assert isinstance(request, StepRequest)
    obs = request.observation
    assert obs.images.shape == (2, 3, 32, 48) and obs.images.dtype == np.uint8
    assert obs.images[0].max() == 0 and obs.images[1].min() == 1  # front, then wrist
    assert obs.state.dtype == np.float32 and obs.executed == 8


def test_reset_keeps_demo_and_optional_observation() -> None:
    demo = np.zeros((10, 20, 20, 3), np.uint8)
    request = parse_request({"reset": True, "prompt": "go", "demo": demo, "seed": 3}, _spec())
    assert isinstance(request, ResetRequest) and request.observation is None and request.seed == 3
    with_obs = parse_request({"reset": True, "prompt": "go", "demo": demo, **_step()}, _spec())
    assert with_obs.observation is not None
    no_demo = parse_request({"reset": True, "prompt": "go", "demo": demo}, _spec(demo_mode="none"))
    assert no_demo.demo is None and no_demo.demo_ignored


@pytest.mark.parametrize(
    ("message", "field", "expected"),
    [
        ([1, 2], "", "expected a msgpack map"),
        (_step(state=None), "state", "expected a float array of shape (8,)"),
        ({"images": _images()}, "state", "missing"),
        (_step(state=np.zeros(7)), "state", "got shape (7,)"),
        (_step(state=np.zeros(8, np.int32)), "state", "dtype int32"),
        (_step(state=np.full(8, np.nan)), "state", "NaN"),
        (_step(images={"front": np.zeros((32, 48, 3), np.uint8)}), "images", "missing camera"),
        (_step(images={**_images(), "top": np.zeros((32, 48, 3), np.uint8)}), "images['top']", "unknown"),
        (_step(images={**_images(), "wrist": np.zeros((32, 48, 3), np.uint8)}), "images['wrist']", "twice"),
        (
            _step(images={**_images(), "front": np.zeros((32, 48, 3), np.float32)}),
            "images['front']",
            "float32",
        ),
        (
            _step(images={**_images(), "front": np.zeros((3, 32, 48), np.uint8)}),
            "images['front']",
            "channels",
        ),
        (_step(images={**_images(), "front": np.zeros((32, 32, 3), np.uint8)}), "images['front']", "aspect"),
        (_step(executed=17), "executed", "[0, 16]"),
        (_step(executed=True), "executed", "integer"),
        (_step(prompt="go"), "prompt", "only allowed together with 'reset'"),
        (_step(stat=1), "stat", "did you mean 'state'"),
        ({"reset": 1, "prompt": "go"}, "reset", "True or False"),
        ({"reset": True, "prompt": "", "demo": np.zeros((2, 8, 8, 3), np.uint8)}, "prompt", "non-empty"),
        ({"reset": True, "prompt": "go"}, "demo", "needs a (T, H, W, 3) uint8 demo"),
        ({"reset": True, "prompt": "go", "demo": np.zeros((2, 8, 8), np.uint8)}, "demo", "shape (2, 8, 8)"),
        ({"reset": True, "prompt": "go", "demo": np.zeros((0, 8, 8, 3), np.uint8)}, "demo", "T >= 1"),
        ({"reset": True, "prompt": "go", "demo": np.zeros((2, 8, 8, 3)), "seed": -1}, "demo", "float64"),
        (
            {"reset": True, "prompt": "go", "demo": np.zeros((2, 8, 8, 3), np.uint8), "seed": -1},
            "seed",
            "got -1",
        ),
        (
            {"reset": True, "prompt": "go", "demo": np.zeros((1, 8, 8, 3), np.uint8), "episode_length": 0},
            "episode_length",
            "[1,",
        ),
    ],
)
def test_malformed_requests_name_the_field(message: object, field: str, expected: str) -> None:
    with pytest.raises(ProtocolError) as info:
        parse_request(message, _spec())
    assert info.value.field == field
    assert expected in str(info.value)


def test_same_aspect_images_are_resized_like_training() -> None:
    from framework.data.demos import resize_frames

    image = np.random.default_rng(0).integers(0, 255, (64, 96, 3), dtype=np.uint8)
    fitted = fit_image(image, (32, 48), "images['front']")
    np.testing.assert_array_equal(fitted, resize_frames(image[None], (32, 48))[0].numpy())


def test_demo_sampled_like_training() -> None:
    video = np.arange(10, dtype=np.uint8)[:, None, None, None] * np.ones((10, 24, 24, 3), np.uint8)
    frames = _spec().demo_processor.from_video(video)
    assert frames.shape == (4, 3, 24, 24)
    assert frames[:, 0, 0, 0].tolist() == [0, 3, 6, 9]  # np.round(np.linspace(0, 9, 4))
    everything = _spec(demo_mode="all", demo_num_frames=None, demo_image_size=12).demo_processor
    assert everything.from_video(video).shape == (
        10,
        3,
        12,
        12,
    )
