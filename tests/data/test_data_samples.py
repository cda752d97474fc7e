"""Training samples: shapes, the past-the-end rule, normalization, extras, demo frames, the DataLoader."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch
from data_helpers import LENGTHS, TASKS, expected_action, expected_state, fixture_root

from framework.core.errors import DatasetError
from framework.core.method import DemoVideo, ExtraFeature
from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.loader import collate, make_dataloader
from framework.data.normalize import Normalizer
from framework.data.samples import TrainingSamples

CAMERAS = ["observation.images.agentview", "observation.images.wrist"]
H = 16


def _samples(ds: LeRobotV3Dataset, mode: str = "min_max", **kwargs) -> TrainingSamples:
    norm = Normalizer(ds.stats, {"observation.state": mode, "action": mode})
    return TrainingSamples(ds, CAMERAS, "observation.state", "action", H, norm, embodiment_id=7, **kwargs)


def test_sample_keys_shapes_and_values(fixture_path):
    ds = LeRobotV3Dataset(fixture_path)
    samples = _samples(ds)
    assert len(samples) == 39
    assert samples.locate(13) == (1, 1)
    s = samples[13]
    assert set(s) == {
        "images", "image_mask", "state", "actions", "action_is_pad", "instruction",
        "embodiment_id", "episode_index", "frame_index",
    }  # fmt: skip
    assert s["images"].shape == (2, 3, 64, 64) and s["images"].dtype == torch.uint8
    assert s["image_mask"].tolist() == [True, True]
    assert s["state"].shape == (9,) and s["state"].dtype == torch.float32
    assert s["actions"].shape == (H, 7) and s["actions"].dtype == torch.float32
    assert s["instruction"] == TASKS[1]
    assert (
        s["embodiment_id"].dtype == torch.int64
        and s["embodiment_id"].ndim == 0
        and int(s["embodiment_id"]) == 7
    )
    assert (int(s["episode_index"]), int(s["frame_index"])) == (1, 1)
    # the agentview square of ep 1, f 1 is green at x = 2, y = 24
    green = s["images"][0, :, 24:40, 2:18].float().mean(dim=(1, 2))
    assert green[1] > 200 and green[0] < 40 and green[2] < 40
    # normalization round trip gives back the raw values
    norm = samples.normalizer
    np.testing.assert_allclose(
        norm.unnormalize("observation.state", s["state"]).numpy(), expected_state(1, 1), rtol=1e-5
    )
    raw = norm.unnormalize("action", s["actions"]).numpy()
    np.testing.assert_allclose(raw, np.stack([expected_action(1, f) for f in range(1, 1 + H)]), rtol=1e-5)
    assert s["state"].abs().max() <= 1.0 + 1e-6  # min_max maps into [-1, 1]


def test_padding_past_episode_end(fixture_path):
    ds = LeRobotV3Dataset(fixture_path)
    samples = _samples(ds, mode="identity")
    s = samples[32 + 3]  # episode 2 (7 frames), frame 3
    assert (int(s["episode_index"]), int(s["frame_index"])) == (2, 3)
    pad = s["action_is_pad"]
    assert pad.dtype == torch.bool and pad.tolist() == [False] * 4 + [True] * (H - 4)
    actions = s["actions"].numpy()
    np.testing.assert_array_equal(actions[:4], np.stack([expected_action(2, f) for f in range(3, 7)]))
    np.testing.assert_array_equal(actions[4:], np.repeat(expected_action(2, 6)[None], H - 4, axis=0))
    assert not samples[0]["action_is_pad"][: LENGTHS[0]].any()


def test_extras_at_offsets(fixture_path):
    ds = LeRobotV3Dataset(fixture_path)
    extra = [
        ExtraFeature("observation.state", (0, 2, -1, 10), "future_state"),
        ExtraFeature("observation.images.wrist", (0, 4), "future_wrist"),
    ]
    samples = _samples(ds, extra=extra, episodes=[2, 0])
    assert len(samples) == 7 + 12
    s = samples[5]  # episode 2, frame 5
    assert samples.locate(5) == (2, 5)
    np.testing.assert_array_equal(
        s["future_state"].numpy(), np.stack([expected_state(2, f) for f in (5, 6, 4, 6)])
    )
    assert s["future_state_is_pad"].tolist() == [False, True, False, True]
    assert s["future_wrist"].shape == (2, 3, 64, 64)
    assert s["future_wrist_is_pad"].tolist() == [False, True]
    with pytest.raises(ValueError, match="collide"):
        _samples(ds, extra=[ExtraFeature("action", (0,), "state")])
    first = samples[7]  # episode 0, frame 0: offset -1 is before the start
    assert (int(first["episode_index"]), int(first["frame_index"])) == (0, 0)
    assert first["future_state_is_pad"].tolist() == [False, False, True, False]
    np.testing.assert_array_equal(first["future_state"][2].numpy(), expected_state(0, 0))


def test_demo_frames_same_embodiment(fixture_path):
    ds = LeRobotV3Dataset(fixture_path)
    samples = _samples(ds, demo=DemoVideo(num_frames=5, camera="observation.images.agentview"))
    s = samples[13]
    assert s["demo_frames"].shape == (5, 3, 64, 64) and s["demo_frames"].dtype == torch.uint8
    picks = np.round(np.linspace(0, 19, 5)).astype(int)
    want = torch.from_numpy(ds.read_frames("observation.images.agentview", 1, picks)).permute(0, 3, 1, 2)
    assert torch.equal(s["demo_frames"], want)
    small = _samples(ds, demo=DemoVideo(num_frames=3, image_size=32))[0]["demo_frames"]
    assert small.shape == (3, 3, 32, 32)


def test_demo_frames_from_paired_dataset(synthetic_images):
    robot, demo = (LeRobotV3Dataset(p) for p in synthetic_images)
    norm = Normalizer(robot.stats, {"observation.state": "min_max", "action": "mean_std"})
    cams = ["observation.images.front", "observation.images.wrist"]
    request = DemoVideo(num_frames=8, camera="observation.images.side", image_size=16)
    samples = TrainingSamples(
        robot, cams, "observation.state", "action", 4, norm, 31, demo=request, demo_dataset=demo
    )
    pairs = {r: d for d, r in demo.read_meta_json("pairing.json")["pairs"]}
    index = robot.episode(0).length + 2  # episode 1
    s = samples[index]
    assert int(s["episode_index"]) == 1
    assert s["demo_frames"].shape == (8, 3, 16, 16)
    length = demo.episode(pairs[1]).length
    last = demo.read_frames("observation.images.side", pairs[1], [length - 1])[0]
    resized_mean = s["demo_frames"][-1].float().mean(dim=(1, 2)).numpy()
    np.testing.assert_allclose(resized_mean, last.reshape(-1, 3).mean(axis=0), atol=3.0)
    assert s["images"].shape == (2, 3, 32, 32)


def test_missing_pairing_is_a_dataset_error(synthetic_images):
    robot = LeRobotV3Dataset(synthetic_images[0])
    norm = Normalizer(robot.stats, {"observation.state": "identity", "action": "identity"})
    request = DemoVideo(num_frames=4)
    with pytest.raises(DatasetError, match=r"pairing\.json"):  # a demo dataset without meta/pairing.json
        TrainingSamples(
            robot,
            ["observation.images.front"],
            "observation.state",
            "action",
            4,
            norm,
            0,
            demo=request,
            demo_dataset=robot,
        )
    with pytest.raises(KeyError, match="did you mean"):
        TrainingSamples(robot, ["observation.images.frnt"], "observation.state", "action", 4, norm, 0)


def test_collate_and_dataloader_with_workers():
    ds = LeRobotV3Dataset(fixture_root("video"))
    samples = _samples(ds, extra=[ExtraFeature("observation.state", (1,), "next_state")])
    samples = pickle.loads(pickle.dumps(samples))  # must survive being sent to workers
    sampler = list(range(39))[::-1]
    serial = list(make_dataloader(samples, batch_size=8, sampler=sampler, num_workers=0))
    loader = make_dataloader(samples, batch_size=8, sampler=sampler, num_workers=2, prefetch_factor=2)
    assert (loader.persistent_workers and not loader.pin_memory) or torch.cuda.is_available()
    batches = list(loader)
    assert len(batches) == 5
    b = batches[0]
    assert b["images"].shape == (8, 2, 3, 64, 64)
    assert b["actions"].shape == (8, H, 7)
    assert b["embodiment_id"].shape == (8,)
    assert isinstance(b["instruction"], list) and len(b["instruction"]) == 8
    assert b["next_state_is_pad"].shape == (8, 1)
    for a, c in zip(serial, batches, strict=True):
        for key in ("state", "actions", "action_is_pad", "frame_index", "images"):
            assert torch.equal(a[key], c[key]), key
        assert a["instruction"] == c["instruction"]
    assert batches[-1]["state"].shape == (7, 9)
    with pytest.raises(ValueError, match="keys"):
        collate([{"a": torch.zeros(1)}, {"b": torch.zeros(1)}])
