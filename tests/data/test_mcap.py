"""MCAP import / export: resampling, value-by-value checks, errors naming topics, the CLI round trip."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap_helpers import (
    CAMERA,
    EEF,
    JOINT_OFFSETS,
    JOINTS,
    SIZE,
    colour,
    held,
    times,
    write_json_mcap,
    write_ros2_mcap,
)

from framework.core.errors import ConfigError, DatasetError
from framework.data.lerobot_v3 import LeRobotV3Dataset
from framework.data.mcap_io.importer import import_mcap
from framework.data.traces import project_points

FPS = 10
K = [[32.0, 0.0, 15.5], [0.0, 32.0, 15.5], [0.0, 0.0, 1.0]]
EYE = [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]


def ticks() -> list[int]:
    """Expected output times: from the latest first message, every 1/FPS s, up to the earliest last one."""
    streams = [times(*CAMERA), times(*JOINTS), times(*EEF)]
    t0, end = max(s[0] for s in streams), min(s[-1] for s in streams)
    out, k = [], 0
    while t0 + round(k * 1e9 / FPS) <= end:
        out.append(t0 + round(k * 1e9 / FPS))
        k += 1
    return out


def json_map(tmp: Path, **extra: object) -> Path:
    mapping = {
        "fps": FPS,
        "robot_type": "panda",
        "instruction": "pick the red block",
        "instructions": {"ep1.mcap": "push the cup"},
        "use_videos": False,
        "cameras": {"front": {"topic": "/camera/front", "calibration": {"intrinsics": K,
                                                                         "extrinsics_world_to_camera": EYE}}},
        "state": [{"topic": "/joint_states", "joints": ["j1", "j2"]}],
        "gripper": {"topic": "/joint_states", "joints": ["finger"]},
        "eef_pos": {"topic": "/eef_pose", "field": "pose.position"},
        **extra,
    }  # fmt: skip
    path = tmp / "map.yaml"
    path.write_text(yaml.safe_dump(mapping, sort_keys=False))
    return path


@pytest.fixture
def recordings(tmp_path: Path) -> Path:
    folder = tmp_path / "rec"
    folder.mkdir()
    write_json_mcap(folder / "ep0.mcap")
    write_json_mcap(folder / "ep1.mcap", offset=1)
    return folder


def test_json_import_resamples_value_by_value(tmp_path: Path, recordings: Path) -> None:
    result = import_mcap(recordings, json_map(tmp_path), tmp_path / "ds")
    ds = LeRobotV3Dataset(tmp_path / "ds")
    expected = ticks()
    assert result["episodes"] == 2 and ds.num_episodes == 2 and ds.fps == FPS and ds.robot_type == "panda"
    assert [ds.episode(e).length for e in (0, 1)] == [len(expected)] * 2 == [10, 10]
    assert [ds.episode(e).tasks[0] for e in (0, 1)] == ["pick the red block", "push the cup"]
    assert ds.features["observation.state"]["names"] == ["j1", "j2", "finger"]
    assert ds.features["observation.eef_pos"]["names"] == [
        "pose.position.x",
        "pose.position.y",
        "pose.position.z",
    ]
    cam, js, eef = times(*CAMERA), times(*JOINTS), times(*EEF)
    for ep, offset in ((0, 0), (1, 1)):
        cols = ds.read_columns(ep, ["timestamp", "observation.state", "action", "observation.eef_pos"])
        np.testing.assert_allclose(cols["timestamp"], np.arange(10) / FPS, atol=1e-6)
        state = np.array([[held(js, t) + JOINT_OFFSETS[j] + offset for j in ("j1", "j2", "finger")]
                          for t in expected], np.float32)  # fmt: skip
        np.testing.assert_array_equal(cols["observation.state"], state)
        np.testing.assert_array_equal(cols["action"], np.concatenate([state[1:], state[-1:]]))
        eef_pos = np.array([[0.01 * held(eef, t), 0.1, 0.5] for t in expected], np.float32)
        np.testing.assert_array_equal(cols["observation.eef_pos"], eef_pos)
        images = ds.read_frames("observation.images.front", ep, np.arange(10))
        for k, t in enumerate(expected):
            np.testing.assert_array_equal(images[k], colour(held(cam, t) + offset))
    # the held camera frames are 0, 1, 3, 4, 6, ...: some recorded frames are dropped, none repeated
    assert [held(cam, t) for t in expected][:4] == [0, 1, 3, 4]
    # calibration: meta/cameras.json (the add-traces schema), width/height from the images, trace labels
    cameras = json.loads((tmp_path / "ds" / "meta" / "cameras.json").read_text())
    front = cameras["observation.images.front"]
    assert front["intrinsics"] == K and front["extrinsics_world_to_camera"] == EYE
    assert (front["width"], front["height"], front["static"]) == (SIZE, SIZE, True)
    cols = ds.read_columns(
        0, ["observation.eef_pos", "observation.trace.front", "observation.trace_valid.front"]
    )
    uv, valid, _ = project_points(cols["observation.eef_pos"], np.array(K), np.array(EYE), SIZE, SIZE)
    np.testing.assert_array_equal(cols["observation.trace.front"], uv)
    assert cols["observation.trace_valid.front"].tolist() == valid.astype(np.float32).tolist() == [1.0] * 10
    sources = json.loads((tmp_path / "ds" / "meta" / "mcap.json").read_text())
    assert [e["file"] for e in sources["episodes"]] == ["ep0.mcap", "ep1.mcap"]
    assert sources["episodes"][0]["start_time_ns"] == expected[0]


def test_ros2_import_raw_compressed_split_joints_and_tf(tmp_path: Path) -> None:
    write_ros2_mcap(tmp_path / "ros.mcap")
    mapping = {
        "fps": FPS,
        "instruction": "stack",
        "vcodec": "h264",
        "cameras": {"front": {"topic": "/front/image_raw"},
                    "wrist": {"topic": "/wrist/image/compressed", "resize": [16, 24]}},
        "state": [{"topic": "/joint_states", "joints": ["j2", "j1"]}, {"topic": "/joint_states",
                                                                        "joints": ["finger"]}],
        "eef_pos": {"topic": "/tf", "child_frame": "ee_link"},
        "action": {"kind": "command", "command": [{"topic": "/tf", "child_frame": "ee_link",
                                                   "field": "rotation", "names": ["qx", "qy", "qz", "qw"]}]},
    }  # fmt: skip
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(mapping))
    import_mcap(tmp_path / "ros.mcap", tmp_path / "map.yaml", tmp_path / "ds")
    ds = LeRobotV3Dataset(tmp_path / "ds")
    expected, js, eef = ticks(), times(*JOINTS), times(*EEF)
    finger = [t + 1 for t in js]  # the finger messages come 1 ns after the arm's
    cols = ds.read_columns(0, ["observation.state", "observation.eef_pos", "action"])
    state = [[held(js, t) + 0.5, held(js, t), held(finger, t) + 1000.0] for t in expected]
    np.testing.assert_array_equal(cols["observation.state"], np.array(state, np.float32))
    np.testing.assert_array_equal(
        cols["observation.eef_pos"][:, 0], [np.float32(0.01 * held(eef, t)) for t in expected]
    )
    np.testing.assert_array_equal(cols["action"], np.tile([0.0, 0.0, 0.0, 1.0], (10, 1)))
    assert ds.features["action"]["names"] == ["qx", "qy", "qz", "qw"]
    assert ds.features["observation.images.wrist"]["shape"] == [16, 24, 3]
    front = ds.read_frames("observation.images.front", 0, np.arange(10)).astype(int)
    for k, t in enumerate(expected):  # h264: close, not exact
        assert np.abs(front[k] - colour(held(times(*CAMERA), t))).mean() < 6
    assert not (tmp_path / "ds" / "meta" / "cameras.json").exists()  # no calibration mapped


def test_missing_topic_is_named_and_nothing_is_left(tmp_path: Path, recordings: Path) -> None:
    bad = json_map(tmp_path, eef_pos={"topic": "/nope", "field": "pose.position"})
    with pytest.raises(DatasetError) as err:
        import_mcap(recordings, bad, tmp_path / "ds")
    message = str(err.value)
    assert "ep0.mcap" in message and "/nope" in message
    assert "/camera/front (foxglove.CompressedImage, json, 15 msgs)" in message and "/diagnostics" in message
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.yaml", "rec"]


def test_bad_field_in_a_later_file_leaves_nothing(tmp_path: Path, recordings: Path) -> None:
    write_ros2_mcap(recordings / "ep2.mcap")  # same topics but a JointState and a TF pose, no PoseInFrame
    with pytest.raises(DatasetError) as err:
        import_mcap(recordings, json_map(tmp_path), tmp_path / "ds")
    message = str(err.value)
    assert "ep2.mcap" in message and "/camera/front" in message  # the ROS file lacks the JSON camera topic
    (recordings / "ep2.mcap").unlink()
    write_json_mcap(recordings / "ep2.mcap")
    wrong = json_map(tmp_path, eef_pos={"topic": "/eef_pose", "field": "pose.orientation"})
    with pytest.raises(DatasetError, match=r"topic '/eef_pose': field 'pose.orientation': no 'orientation'"):
        import_mcap(recordings, wrong, tmp_path / "ds")
    joint = json_map(tmp_path, gripper={"topic": "/joint_states", "joints": ["thumb"]})
    with pytest.raises(
        DatasetError, match=r"joint 'thumb': no message has this joint \(joints seen: finger, j1"
    ):
        import_mcap(recordings, joint, tmp_path / "ds")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.yaml", "rec"]


def test_map_file_is_strict(tmp_path: Path, recordings: Path) -> None:
    with pytest.raises(ConfigError, match=r"map.yaml: cameras.front.topik: unknown key 'topik'"):
        import_mcap(recordings, json_map(tmp_path, cameras={"front": {"topik": "/x"}}), tmp_path / "ds")
    with pytest.raises(ConfigError, match="demo_only: true takes cameras only; remove"):
        import_mcap(recordings, json_map(tmp_path, demo_only=True), tmp_path / "ds")


def test_demo_only_import_pairs_with_a_robot_dataset(tmp_path: Path, recordings: Path) -> None:
    mapping = {"fps": 5, "robot_type": "human", "demo_only": True, "instruction": "pick the red block",
               "use_videos": False, "cameras": {"ego": {"topic": "/camera/front"}},
               "pairing": {"paired_with": "robot"}}  # fmt: skip
    (tmp_path / "demo.yaml").write_text(yaml.safe_dump(mapping))
    import_mcap(recordings, tmp_path / "demo.yaml", tmp_path / "demo")
    ds = LeRobotV3Dataset(tmp_path / "demo")
    assert sorted(ds.features) == sorted(
        ["observation.images.ego", "timestamp", "frame_index", "episode_index", "index", "task_index"]
    )
    cam = times(*CAMERA)  # camera only: the episode spans the camera's own messages
    assert ds.episode(0).length == len([t for t in range(15) if cam[0] + round(t * 2e8) <= cam[-1]]) == 5
    pairing = json.loads((tmp_path / "demo" / "meta" / "pairing.json").read_text())
    assert pairing == {"paired_with": "robot", "pairs": [[0, 0], [1, 1]]}


def test_export_dataset_reads_back(tmp_path: Path, recordings: Path) -> None:
    from mcap.reader import make_reader

    from framework.data.mcap_io.exporter import EpisodeSource, export_mcap
    from framework.data.mcap_io.signals import decode_image

    import_mcap(recordings, json_map(tmp_path), tmp_path / "ds")
    result = export_mcap(EpisodeSource(tmp_path / "ds", 1), tmp_path / "out.mcap")
    assert not result["predicted_traces"]
    with open(tmp_path / "out.mcap", "rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        counts = {summary.channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items()}
        messages = {}
        for _, channel, message in reader.iter_messages():
            messages.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert {t: s.name for t, s in schemas.items()} == {
        "/camera/front": "foxglove.CompressedImage",
        "/camera/front/annotations": "foxglove.ImageAnnotations",
        "/eef/trajectory": "foxglove.PosesInFrame",
        "/eef/pose": "foxglove.PoseInFrame",
        "/state": "dcvla.Vector",
        "/action": "dcvla.Vector",
    }
    assert all(s.encoding == "jsonschema" and json.loads(s.data)["title"] == s.name for s in schemas.values())
    assert counts == {"/camera/front": 10, "/camera/front/annotations": 10, "/eef/trajectory": 1,
                      "/eef/pose": 10, "/state": 10, "/action": 10}  # fmt: skip
    expected = ticks()
    assert [t for t, _ in messages["/camera/front"]] == expected  # the recording's own clock (meta/mcap.json)
    first = messages["/camera/front"][3][1]
    assert first["format"] == "jpeg" and first["timestamp"] == {"sec": expected[3] // 10**9,
                                                                "nsec": expected[3] % 10**9}  # fmt: skip
    image = decode_image(first, "/camera/front").astype(int)
    assert (
        image.shape == (SIZE, SIZE, 3)
        and np.abs(image - colour(held(times(*CAMERA), expected[3]) + 1)).mean() < 4
    )
    assert messages["/state"][0][1]["names"] == ["j1", "j2", "finger"]
    assert len(messages["/eef/trajectory"][0][1]["poses"]) == 10
    labels = messages["/camera/front/annotations"][0][1]["points"]
    assert [a["type"] for a in labels] == [3, 1] and len(labels[0]["points"]) == 5  # t + 5 .. t + 25, clamped
    assert metadata["episode"]["task"] == "push the cup" and metadata["episode"]["episode"] == "1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "map.yaml", "out.mcap", "rec"]


def test_cli_import_train_export_round_trip(tmp_path: Path, recordings: Path, capsys) -> None:
    from mcap.reader import make_reader

    from framework.cli import main
    from tests.helpers import write_experiment

    assert main(["data", "import-mcap", str(recordings), "--map", str(json_map(tmp_path)), "--out",
                 str(tmp_path / "ds")]) == 0  # fmt: skip
    assert "2 episode(s), 20 frames" in capsys.readouterr().out
    exp = write_experiment(tmp_path / "exp.yaml", (tmp_path / "ds", tmp_path / "ds"), steps=2,
                           checkpoint_every=2, batch_size=2, warmup_steps=0)  # fmt: skip
    assert main(["train", str(exp), "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    out = tmp_path / "run.mcap"
    assert main(["data", "export-mcap", str(tmp_path / "run"), "--out", str(out), "--episode", "0"]) == 0
    assert "messages on 6 topics" in capsys.readouterr().out  # no_demo predicts no traces: data only
    with open(out, "rb") as handle:
        summary = make_reader(handle).get_summary()
    assert {c.topic for c in summary.channels.values()} >= {"/camera/front", "/action", "/eef/pose"}
    assert main(["data", "import-mcap", str(recordings), "--map", str(tmp_path / "nope.yaml"), "--out",
                 str(tmp_path / "ds2")]) == 2  # fmt: skip
    assert "nope.yaml: map file is missing" in capsys.readouterr().err


def test_export_run_draws_predicted_traces(tmp_path: Path, recordings: Path) -> None:
    from mcap.reader import make_reader

    from framework.config.loader import load_experiment
    from framework.results.run_mcap import export_episode
    from framework.training.loop import train
    from tests.helpers import write_experiment

    import_mcap(recordings, json_map(tmp_path), tmp_path / "ds")
    exp = write_experiment(tmp_path / "exp.yaml", (tmp_path / "ds", tmp_path / "ds"), steps=1,
                           checkpoint_every=1, batch_size=2, warmup_steps=0)  # fmt: skip
    config = yaml.safe_load(exp.read_text())
    config["method"] = {"type": "seetraceact", "trace_cameras": ["front"], "encoder_image_size": 32}
    del config["data"]["demo_dataset"]  # the robot's own episodes are the demos
    exp.write_text(yaml.safe_dump(config))
    (run,) = load_experiment(exp)
    train(run, tmp_path / "run", progress=False)
    result = export_episode(tmp_path / "run", tmp_path / "run.mcap", trace_every=4)
    assert result["predicted_traces"]
    with open(tmp_path / "run.mcap", "rb") as handle:
        notes = [
            json.loads(m.data) for _, _, m in make_reader(handle).iter_messages(["/camera/front/annotations"])
        ]
    assert len(notes) == 10
    colours = [{a["outline_color"]["r"] for a in n["points"]} for n in notes]
    assert all(1.0 in c for c in colours[:1])  # frame 0 has a predicted (red) trace
    predicted = [a for a in notes[0]["points"] if a["outline_color"]["r"] == 1.0 and a["type"] == 1]
    assert predicted and all(0 <= p["x"] <= SIZE and 0 <= p["y"] <= SIZE for p in predicted[0]["points"])
