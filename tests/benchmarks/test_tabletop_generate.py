"""``dcvla data generate tabletop``: seeds, staging, resume after a kill, pairing, CLI and ``data info``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from framework.benchmarks.tabletop import generate as gen
from framework.benchmarks.tabletop.generate import GenerationConfig, Slot, candidate_seed, slots
from framework.core.errors import InvalidInputError

TASK = "press_button"


def _config(**kw) -> GenerationConfig:
    base = dict(tasks=(TASK,), episodes=2, eval_seeds=1, image_size=64, vcodec="libsvtav1")
    return GenerationConfig(**{**base, **kw})


def test_candidate_seeds_are_pure_and_distinct_per_split() -> None:
    config = _config()
    a = candidate_seed(config, Slot(TASK, "train", 0), 0)
    assert a == candidate_seed(_config(), Slot(TASK, "train", 0), 0)
    others = {
        candidate_seed(config, Slot(TASK, "eval", 0), 0),
        candidate_seed(config, Slot(TASK, "train", 1), 0),
        candidate_seed(config, Slot(TASK, "train", 0), 1),
        candidate_seed(_config(seed=1), Slot(TASK, "train", 0), 0),
    }
    assert a not in others and len(others) == 4


def test_slots_order_and_bad_settings() -> None:
    assert [s.name for s in slots(_config())] == [
        "press_button-train-00000",
        "press_button-train-00001",
        "press_button-eval-00000",
    ]
    with pytest.raises(InvalidInputError, match="unknown task"):
        GenerationConfig(tasks=("press_the_moon",))
    with pytest.raises(InvalidInputError, match="--episodes"):
        _config(episodes=-1)


def test_a_split_gives_its_seen_tasks_held_out_evaluation_seeds() -> None:
    config = GenerationConfig(
        tasks=("close_laptop", "press_button"), split="real_world", episodes=3, eval_seeds=2
    )
    assert [s.name for s in slots(config)] == [
        "close_laptop-train-00000",  # close_laptop is a seen task of real_world, press_button an unseen one
        "close_laptop-train-00001",
        "close_laptop-train-00002",
        "close_laptop-eval-00000",  # held-out seeds of the seen task
        "close_laptop-eval-00001",
        "press_button-eval-00000",
        "press_button-eval-00001",
    ]
    assert (gen.eval_split(config, "close_laptop"), gen.eval_split(config, "press_button")) == (
        "seen",
        "unseen",
    )
    assert gen.eval_split(_config(), TASK) == "seen"  # without a split every task trains
    train = {candidate_seed(config, s, k) for s in slots(config) if s.split == "train" for k in range(8)}
    held_out = {candidate_seed(config, s, k) for s in slots(config) if s.split == "eval" for k in range(8)}
    assert not train & held_out


def test_staging_round_trip_and_corrupt_file(tmp_path: Path) -> None:
    slot = Slot(TASK, "train", 3)
    result = gen.SlotResult(slot, 42, {"panda": 1, "demo": 1}, {"panda": 1, "demo": 1}, {"robot": 5}, 0.1)
    arrays = {"robot/action": np.arange(10, dtype=np.float32).reshape(5, 2)}
    gen.stage(tmp_path, result, arrays)
    loaded, back = gen.load_staged(tmp_path, slot)
    assert loaded == result and np.array_equal(back["robot/action"], arrays["robot/action"])
    assert gen.load_staged(tmp_path, Slot(TASK, "train", 4)) is None
    path = tmp_path / gen.STAGING / f"{slot.name}.npz"
    path.write_bytes(path.read_bytes()[:20])
    with pytest.raises(InvalidInputError, match="unreadable staged slot"):
        gen.load_staged(tmp_path, slot)


def _read_dataset(root: Path) -> dict:
    """Every data parquet table, every decoded video frame and the meta JSON files of a dataset."""
    from framework.data.lerobot_v3 import LeRobotV3Dataset

    ds = LeRobotV3Dataset(root)
    tables = {
        p.relative_to(root).as_posix(): pq.read_table(p) for p in sorted(root.glob("data/**/*.parquet"))
    }
    frames = {}
    for episode in range(ds.num_episodes):
        length = ds.episodes[episode].length
        for cam in ds.camera_keys:
            frames[(episode, cam)] = ds.read_frames(cam, episode, list(range(length)))
    meta = {p.name: json.loads(p.read_text()) for p in sorted((root / "meta").glob("*.json"))}
    return {"tables": tables, "frames": frames, "meta": meta, "cameras": ds.camera_keys}


def test_cli_generation_killed_midway_resumes_to_the_same_datasets(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    """The README command (at 32 px) succeeds and ``data info`` shows the sets; a killed run resumes equal."""
    pytest.importorskip("robosuite")
    from framework.cli import main

    config = _config(episodes=1, eval_seeds=1)
    whole = tmp_path / "whole"
    argv = ["data", "generate", "tabletop", "--tasks", TASK, "--episodes", "1", "--eval-seeds", "1"]
    argv += ["--image-size", "64", "--vcodec", "libsvtav1", "--no-progress", "--out", str(whole)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "press_button" in printed and "demos_gr1" in printed
    assert main(["data", "info", str(whole)]) == 0
    info = json.loads(capsys.readouterr().out)["datasets"]
    assert set(info) == {
        gen.ROBOT_SET,
        gen.DEMO_SET,
        gen.DEMO_PANDA_SET,
        gen.EVAL_GR1_SET,
        gen.EVAL_PANDA_SET,
    }
    robot, demos = info[gen.ROBOT_SET], info[gen.DEMO_SET]
    assert robot["robot_type"] == "panda" and demos["robot_type"] == "gr1" and demos["has_pairing"]
    assert robot["cameras"] == [f"observation.images.{c}" for c in ("front", "side", "wrist")]
    assert demos["cameras"] == [gen.DEMO_KEY]
    assert set(robot["trace_columns"]) == {
        f"observation.{kind}.{cam}" for kind in ("trace", "trace_valid") for cam in ("front", "side")
    }
    # paired episodes start from identical object states, each read back from its own simulator
    robot_meta = json.loads((whole / gen.ROBOT_SET / "meta" / "benchmark.json").read_text())["episodes"]
    demo_meta = json.loads((whole / gen.DEMO_SET / "meta" / "benchmark.json").read_text())["episodes"]
    pairs = json.loads((whole / gen.DEMO_SET / "meta" / "pairing.json").read_text())["pairs"]
    for demo, episode in pairs:
        a, b = robot_meta[episode]["initial_state"], demo_meta[demo]["initial_state"]
        assert a.keys() == b.keys()
        for name in a:
            np.testing.assert_allclose(a[name], b[name], atol=1e-9, err_msg=name)

    parts = tmp_path / "parts"
    real = gen.make_slot
    calls = {"n": 0}

    def dies_after_one(*args, **kwargs):
        if calls["n"] == 1:
            raise KeyboardInterrupt  # the process is killed while making the second slot
        calls["n"] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(gen, "make_slot", dies_after_one)
    with pytest.raises(KeyboardInterrupt):
        gen.generate(config, parts, progress=False)
    staged = sorted(p.name for p in (parts / gen.STAGING).glob("*.npz"))
    assert staged == [f"{TASK}-train-00000.npz"]
    assert not (parts / gen.ROBOT_SET).exists()  # nothing half-written is visible
    monkeypatch.setattr(gen, "make_slot", real)
    manifest = gen.generate(config, parts, progress=False)
    assert manifest["throughput"]["slots_made"] == 1
    for name in (gen.ROBOT_SET, gen.DEMO_SET, gen.DEMO_PANDA_SET, gen.EVAL_GR1_SET, gen.EVAL_PANDA_SET):
        a, b = _read_dataset(whole / name), _read_dataset(parts / name)
        assert a["tables"].keys() == b["tables"].keys()
        for key in a["tables"]:
            assert a["tables"][key].equals(b["tables"][key]), f"{name}/{key}"
        for key in a["frames"]:
            np.testing.assert_array_equal(a["frames"][key], b["frames"][key], err_msg=f"{name} {key}")
        assert a["meta"] == b["meta"]
    seeds = [json.loads((d / gen.SEEDS_FILE).read_text()) for d in (whole, parts)]
    assert seeds[0] == seeds[1]
    assert not (parts / gen.STAGING).exists()
    # a finished generation is reported, not redone; other settings are refused
    assert gen.generate(config, parts, progress=False)["episodes"] == manifest["episodes"]
    with pytest.raises(InvalidInputError, match="episodes"):
        gen.generate(_config(episodes=3), parts, progress=False)


@pytest.mark.slow  # two generations of three GR1-paired slots: ~90 s on 2 cores
def test_split_generation_writes_seen_seeds_and_completes_an_old_benchmark(tmp_path: Path) -> None:
    """Acceptance 1 at test size: a split's seen task gets held-out seeds (states unlike any training
    episode's); a benchmark from before (no seen seeds) is completed without touching its training sets."""
    pytest.importorskip("robosuite")
    from framework.cli import main

    out = tmp_path / "bench"
    argv = [
        "data",
        "generate",
        "tabletop",
        "--split",
        "real_world",
        "--tasks",
        "pick_coke",
        "press_button",
    ]
    argv += ["--episodes", "1", "--eval-seeds", "1", "--image-size", "32", "--vcodec", "h264"]
    assert main([*argv, "--no-progress", "--out", str(out)]) == 0
    seeds = json.loads((out / gen.SEEDS_FILE).read_text())["seeds"]
    assert [(s["task"], s["split"]) for s in seeds] == [("pick_coke", "seen"), ("press_button", "unseen")]
    robot = json.loads((out / gen.ROBOT_SET / "meta" / "benchmark.json").read_text())["episodes"]
    assert {e["task"] for e in robot} == {"pick_coke"}
    assert seeds[0]["seed"] not in {e["seed"] for e in robot}
    moved = [
        max(abs(a - b) for a, b in zip(seeds[0]["initial_state"][k], e["initial_state"][k], strict=True))
        for e in robot
        for k in e["initial_state"]
    ]
    assert max(moved) > 1e-3  # another layout, not a training episode's

    # a benchmark written before seen tasks had seeds: seeds.json without them, no split keys
    manifest = json.loads((out / gen.MANIFEST).read_text())
    before = {
        name: (out / name / "meta" / "info.json").stat().st_mtime_ns for name in (gen.ROBOT_SET, gen.DEMO_SET)
    }
    old = [{k: v for k, v in s.items() if k != "split"} for s in seeds if s["task"] == "press_button"]
    (out / gen.SEEDS_FILE).write_text(json.dumps({"benchmark": "tabletop", "seeds": old}))
    config = GenerationConfig(
        tasks=("pick_coke", "press_button"),
        split="real_world",
        episodes=1,
        eval_seeds=1,
        image_size=32,
        vcodec="h264",
    )
    assert [s.name for s in gen.missing_eval_slots(config, out, manifest)] == ["pick_coke-eval-00000"]
    from framework.benchmarks.tabletop.benchmark import TabletopBenchmarkConfig

    bench = TabletopBenchmarkConfig().build(out)
    with pytest.raises(
        InvalidInputError, match=r"no evaluation seeds for the seen .*pick_coke.*--split real_world"
    ):
        bench.eval_episodes("cross", None, None, None, 0, 0, split="seen")
    assert [e.split for e in bench.eval_episodes("cross", None, None, None, 0, 0)] == ["unseen"]
    assert main([*argv, "--no-progress", "--out", str(out)]) == 0  # the command the message gives
    assert json.loads((out / gen.SEEDS_FILE).read_text())["seeds"] == seeds  # the same seeds come back
    after = {
        name: (out / name / "meta" / "info.json").stat().st_mtime_ns for name in (gen.ROBOT_SET, gen.DEMO_SET)
    }
    assert after == before  # training sets untouched
    assert json.loads((out / gen.MANIFEST).read_text())["eval_remade"]["slots_made"] == 2
    assert not (out / gen.STAGING).exists() and not (out / ".eval_previous").exists()


def test_a_benchmark_generated_before_a_setting_existed_still_resumes(tmp_path: Path) -> None:
    """A manifest without privileged_state (written before the switch existed) had the default (False)."""
    config = _config()
    old = {k: v for k, v in config.to_json().items() if k != "privileged_state"}
    (tmp_path / gen.MANIFEST).write_text(json.dumps({"generation": old}))
    assert gen._check_manifest(config, tmp_path) == {"generation": old}
    with pytest.raises(InvalidInputError, match=r"privileged_state differ: privileged_state=False"):
        gen._check_manifest(_config(privileged_state=True), tmp_path)
    from framework.benchmarks.tabletop.benchmark import TabletopBenchmarkConfig

    (tmp_path / gen.MANIFEST).write_text(json.dumps({"generation": {**old, "privileged_state": True}}))
    command = TabletopBenchmarkConfig().build(tmp_path).generate_command()
    assert command.endswith(f"--privileged-state --out {tmp_path}")


def test_expert_counts_report_retried_seeds() -> None:
    from framework.benchmarks.tabletop.generate import SlotResult, expert_counts

    def result(index: int, panda: tuple[int, int], demo: tuple[int, int]) -> SlotResult:
        trials = {"panda": panda[0], "demo": demo[0]}
        successes = {"panda": panda[1], "demo": demo[1]}
        return SlotResult(Slot("pick_block", "train", index), 7, trials, successes, {}, 0.0)

    # first seed worked; Panda failed once then both worked; Panda ok twice, the GR1 failed the first seed
    counts = expert_counts([result(0, (1, 1), (1, 1)), result(1, (2, 1), (1, 1)), result(2, (2, 2), (2, 1))])
    assert counts["pick_block"]["retries"] == 2
    assert counts["pick_block"]["panda"] == {"trials": 5, "successes": 4}
    assert counts["pick_block"]["demo"] == {"trials": 4, "successes": 3}
    assert counts["pick_block"]["demonstrator"] == "gr1"
