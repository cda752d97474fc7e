"""``dcvla eval`` on a generated tabletop benchmark: records, summary, resume after a kill, crashing
environments, worker processes, videos."""

from __future__ import annotations

import contextlib
import functools
import io
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from framework.cli import main
from framework.config.schema import EvalConfig
from framework.core.errors import InvalidInputError
from framework.evaluation import evaluate, evaluator
from tests.evaluation.conftest import copy_run
from tests.evaluation.helpers import TASK, faulty_env

SUMMARY_KEYS = {
    "run_dir",
    "checkpoint_step",
    "demos",
    "complete",
    "settings",
    "episodes",
    "successes",
    "tasks",
    "splits",
}


def _records(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "eval" / "episodes.jsonl").read_text().splitlines()]


def _comparable(records: list[dict]) -> list[dict]:
    """Records without their wall time, in seed order."""
    return sorted(
        ({k: v for k, v in r.items() if k != "wall_s"} for r in records), key=lambda r: r["seed_index"]
    )


@pytest.fixture(scope="module")
def reference(no_demo_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted evaluation through the CLI (one worker in this process); its output in cli.txt."""
    run = copy_run(no_demo_run, tmp_path_factory.mktemp("reference") / "run")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["eval", str(run), "--no-progress"]) == 0
    (run.parent / "cli.txt").write_text(out.getvalue())
    return run


def test_evaluation_writes_one_record_per_seed_and_the_summary(reference: Path) -> None:
    records = _records(reference)
    assert [(r["task"], r["seed_index"]) for r in records] == [(TASK, 0), (TASK, 1)]
    for r in records:
        assert set(r) == {
            "task",
            "seed",
            "seed_index",
            "split",
            "demos",
            "success",
            "steps",
            "wall_s",
            "failure",
        }
        assert r["demos"] == "cross" and r["wall_s"] > 0
        assert (r["success"], r["failure"]) in ((True, None), (False, "timeout"))
        assert 1 <= r["steps"] <= 4 and (r["steps"] == 4 or r["success"])
    summary = json.loads((reference / "eval" / "summary.json").read_text())
    assert set(summary) == SUMMARY_KEYS
    assert summary["run_dir"] == str(reference) and summary["checkpoint_step"] == 2
    assert summary["complete"] is True and summary["episodes"] == 2 and summary["demos"] == "cross"
    task = summary["tasks"][TASK]
    assert set(task) == {"split", "episodes", "successes", "success_rate", "failures"}
    assert task["split"] == "seen"  # generated with --tasks (no split): every task trains and is evaluated
    assert summary["splits"] == {
        "seen": {
            "tasks": [TASK],
            "episodes": 2,
            "successes": task["successes"],
            "success_rate": task["success_rate"],
        }
    }
    assert task["episodes"] == 2 and task["success_rate"] == task["successes"] / 2
    assert sum(task["failures"].values()) == 2 - task["successes"]
    settings = json.loads((reference / "eval" / "settings.json").read_text())
    assert settings == summary["settings"]
    assert settings == {
        "checkpoint_step": 2,
        "demos": "cross",
        "split": "all",
        "tasks": [TASK],
        "episodes": None,
        "executed_steps": 3,
        "max_steps": 4,
        "seed": 0,
    }
    out = (reference.parent / "cli.txt").read_text()  # the per-task table and where the files are
    assert TASK in out and f"{100 * task['success_rate']:.1f} %" in out
    assert str(reference / "eval" / "summary.json") in out.replace("\n", "")

    # a finished evaluation reruns as a no-op; other settings are refused without --overwrite
    assert evaluate(reference, progress=False) == summary
    with pytest.raises(InvalidInputError, match=r"other settings.*max_steps: 4 -> 5"):
        evaluate(reference, EvalConfig(max_steps=5), progress=False)
    with pytest.raises(InvalidInputError, match=r"executed_steps: 17 exceeds .* H = 16"):
        evaluate(reference, EvalConfig(executed_steps=17), progress=False)
    assert _records(reference) == records


def test_killed_evaluation_resumes_without_duplicates_or_losses(
    no_demo_run: Path, reference: Path, tmp_path: Path
) -> None:
    run = copy_run(no_demo_run, tmp_path / "run")

    def kill(record: dict) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        evaluate(run, progress=False, on_record=kill)
    assert len(_records(run)) == 1
    partial = json.loads((run / "eval" / "summary.json").read_text())
    assert partial["complete"] is False and partial["episodes"] == 1
    with open(run / "eval" / "episodes.jsonl", "a") as f:  # a kill in the middle of writing a line
        f.write('{"task": "press_button", "seed": 8585')
    summary = evaluate(run, progress=False)
    assert summary["complete"] is True and summary["episodes"] == 2
    assert _comparable(_records(run)) == _comparable(_records(reference))


def test_sigterm_stops_the_evaluation_with_the_finished_episodes_recorded(
    no_demo_run: Path, reference: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SLURM's time limit: the evaluation stops between chunks, exit 143, and a rerun resumes."""
    run = copy_run(no_demo_run, tmp_path / "run")

    def default_action(signum: int, frame: object) -> None:  # stands for the process dying of it
        raise AssertionError("the SIGTERM reached the handler outside the evaluation")

    def terminate(record: dict) -> None:
        os.kill(os.getpid(), signal.SIGTERM)

    # the CLI's evaluate, with a SIGTERM to this process as the first record is written
    monkeypatch.setattr(evaluator, "evaluate", functools.partial(evaluator.evaluate, on_record=terminate))
    previous = signal.signal(signal.SIGTERM, default_action)
    try:
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(["eval", str(run), "--no-progress"])
        assert signal.getsignal(signal.SIGTERM) is default_action  # restored after the evaluation
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert code == 143
    records = run / "eval" / "episodes.jsonl"
    assert f"interrupted by SIGTERM with 1 of 2 episode(s) recorded in {records}" in err.getvalue()
    assert f"resume with: dcvla eval {run} --no-progress" in err.getvalue()
    (first,) = _records(run)  # the second episode never started: nothing recorded for it
    assert first["failure"] in (None, "timeout")
    partial = json.loads((run / "eval" / "summary.json").read_text())
    assert partial["complete"] is False and partial["episodes"] == 1
    summary = evaluate(run, progress=False)
    assert summary["complete"] is True and summary["episodes"] == 2
    assert _comparable(_records(run)) == _comparable(_records(reference))


def test_crashing_env_fails_its_episode_and_the_others_run(
    no_demo_run: Path, reference: Path, tmp_path: Path
) -> None:
    run = copy_run(no_demo_run, tmp_path / "run")
    first, second = _comparable(_records(reference))
    summary = evaluate(
        run, progress=False, make_env=functools.partial(faulty_env, seed=first["seed"], how="raise")
    )
    crashed, survivor = _comparable(_records(run))
    assert crashed["failure"] == "error: RuntimeError: mjWARN_BADQACC: simulation is unstable (injected)"
    assert crashed["success"] is False and crashed["steps"] == 0
    assert survivor == second  # FaultyEnv renders every step, the reference only chunk ends: same physics
    failures = summary["tasks"][TASK]["failures"]
    assert failures.get("error: RuntimeError") == 1 and summary["complete"] is True


@pytest.mark.slow
def test_two_worker_processes_match_one_and_a_dead_worker_is_recorded(
    no_demo_run: Path, reference: Path, tmp_path: Path
) -> None:
    same = copy_run(no_demo_run, tmp_path / "same")
    evaluate(same, EvalConfig(workers=2), progress=False)
    assert _comparable(_records(same)) == _comparable(_records(reference))

    dying = copy_run(no_demo_run, tmp_path / "dying")
    first, second = _comparable(_records(reference))
    make_env = functools.partial(faulty_env, seed=first["seed"], how="exit")
    summary = evaluate(dying, EvalConfig(workers=2), progress=False, make_env=make_env)
    dead, survivor = _comparable(_records(dying))
    assert dead["failure"].startswith("error: WorkerDied: environment worker process died (exit code 3)")
    assert survivor == second and summary["complete"] is True


def test_rollout_video_shows_demo_views_and_traces(sta_run: Path, tmp_path: Path) -> None:
    import av

    from framework.data.video import probe_video

    run = copy_run(sta_run, tmp_path / "run")
    summary = evaluate(run, EvalConfig(episodes=1, videos_per_task=1, demos="same"), progress=False)
    (record,) = _records(run)
    assert record["demos"] == "same" and summary["demos"] == "same"
    videos = list((run / "eval" / "videos").glob("*.mp4"))
    assert [v.name for v in videos] == [f"{TASK}_seed{record['seed']}.mp4"]
    assert probe_video(videos[0])["video.codec"] == "h264"
    with av.open(str(videos[0])) as container:
        frames = np.stack([f.to_ndarray(format="rgb24") for f in container.decode(video=0)])
    # demo, front, side, wrist panels at 128 px (32 px upscaled), a 20 px outcome strip; a frame per step + 1
    assert frames.shape == (record["steps"] + 1, 148, 4 * 128, 3)
    assert frames[:, 128:, :, 0].max() > 150  # the outcome is written (red or green) on the strip


def test_demo_pairs_get_the_whole_demo_and_a_scaled_episode_length(tabletop_bench: Path) -> None:
    from framework.core.method import DataRequirements, DemoFramePair, DemoVideo
    from framework.data.lerobot_v3 import LeRobotV3Dataset
    from framework.evaluation.demos import DemoSource

    root = tabletop_bench / "eval" / "demos_gr1"
    pairs = (tabletop_bench / "robot", tabletop_bench / "demos_gr1")
    pair = DemoSource(DataRequirements(demo_pair=DemoFramePair(interval=2, image_size=16)), root, pairs)
    demo = pair.demo(1)
    length = LeRobotV3Dataset(root).episode(1).length
    robot = LeRobotV3Dataset(tabletop_bench / "robot").episode(0).length
    gr1 = LeRobotV3Dataset(tabletop_bench / "demos_gr1").episode(0).length
    assert demo.frames.shape == (length, 3, 16, 16) and demo.episode is None
    assert demo.episode_length == round(length * robot / gr1)
    video = DemoSource(DataRequirements(demo=DemoVideo(num_frames=4)), root, pairs).demo(1)
    assert video.frames.shape == (4, 3, 32, 32) and video.episode == (root, 1, "observation.images.demo")
    assert DemoSource(DataRequirements(), root, pairs).demo(1).frames is None


def test_predicted_traces_are_opt_in_and_leave_the_actions_alone(sta_run: Path, no_demo_run: Path) -> None:
    from framework.inference import BatchedPolicy

    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (2, 3, 3, 32, 32), dtype=np.uint8)
    states, demo = rng.normal(size=(2, 9)).astype(np.float32), rng.integers(0, 255, (4, 3, 32, 32), np.uint8)
    policy = BatchedPolicy.from_run(sta_run)
    plain = policy.predict([policy.start("press", demo, seed=s) for s in (1, 2)], images, states)
    actions, traces = policy.predict(
        [policy.start("press", demo, seed=s) for s in (1, 2)], images, states, return_traces=True
    )
    np.testing.assert_array_equal(actions, plain)
    assert [sorted(t) for t in traces] == [["front", "side"]] * 2
    points = traces[0]["front"]
    assert points.shape == (5, 2) and np.all(np.isnan(points) | ((points >= 0) & (points <= 1)))
    no_demo = BatchedPolicy.from_run(no_demo_run)
    _, none = no_demo.predict([no_demo.start("press")], images[:1], states[:1], return_traces=True)
    assert none == [None]


def test_env_steps_without_rendering_keep_the_physics() -> None:
    pytest.importorskip("robosuite")
    from framework.benchmarks.tabletop.env import TabletopEnv

    env = TabletopEnv(TASK, cameras=("front",), image_size=32)
    try:
        runs = []
        for render in (True, False):
            env.reset(seed=5)
            states = [env.step(np.full(7, 0.3, np.float32), render=render)[0] for _ in range(3)]
            runs.append(states)
        assert all("images" in s for s in runs[0]) and not any("images" in s for s in runs[1])
        for a, b in zip(*runs, strict=True):
            np.testing.assert_array_equal(a["state"], b["state"])
    finally:
        env.close()


def test_evaluation_demos_are_the_training_demos_sampled_the_same_way(
    sta_run: Path, tabletop_bench: Path
) -> None:
    """The evaluator prepares a demo with the training loader's sampling (frames equal) and finds the
    demo features training cached (a cache hit, no new file); ``cross`` demos are the GR1's, ``same`` the
    Panda's."""
    import torch

    from framework.config.loader import load_experiment
    from framework.core.benchmark import benchmark_for
    from framework.data.dataset import open_dataset
    from framework.evaluation.demos import DemoSource
    from framework.inference import BatchedPolicy
    from framework.training.data import build_training_data

    (run,) = load_experiment(sta_run / "config.yaml")
    data = build_training_data(run.config)
    cache = Path(run.config.data.demo_cache_dir)
    policy = BatchedPolicy.from_run(sta_run, demo_cache_dir=cache)
    requirements = policy.policy.method.data_requirements()
    samples = data.samples_for(requirements)  # without the method: the samples carry demo frames
    sample = samples[0]
    robot_episode = int(sample["episode_index"])
    _, demo_episode = samples.demo_source(robot_episode)
    bench = benchmark_for(None, tabletop_bench / "robot")  # the benchmark beside the dataset
    source = DemoSource(requirements, tabletop_bench / "demos_gr1", bench.training_pairs("cross"))
    demo = source.demo(demo_episode)
    assert torch.equal(demo.frames, sample["demo_frames"])
    before = sorted(p.name for p in cache.rglob("*.safetensors"))
    assert before  # training cached this demo's features
    session = policy.start(sample["instruction"], demo.frames, demo.episode)
    assert sorted(p.name for p in cache.rglob("*.safetensors")) == before  # found, not encoded again
    assert session.demo
    kinds = {d: open_dataset(bench.eval_demo_root(d)).info["robot_type"] for d in ("cross", "same")}
    assert kinds == {"cross": "gr1", "same": "panda"}
