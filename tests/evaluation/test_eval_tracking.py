"""``dcvla eval`` logs success per task and split and one rollout video per task to the run's trackers."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import av
import yaml
from PIL import Image

import tests.evaluation.toy_benchmark  # noqa: F401  (registers toy_reach)
from tests.evaluation.toy_benchmark import SEEDS, TASK
from tests.framework.tracking_helpers import tensorboard_events, wandb_run


def test_eval_logs_success_and_one_video_per_task(tmp_path: Path, offline_wandb: Path) -> None:
    from framework.cli import main

    experiment = {
        "name": "toy",
        "output_dir": str(tmp_path / "outputs"),
        "backbone": {"type": "gr00t_n15", "size": "tiny", "tune_llm": True},
        "method": {"type": "no_demo"},
        "data": {"benchmark": {"type": "toy_reach"}, "num_workers": 0},
        "train": {
            "steps": 2,
            "batch_size": 2,
            "warmup_steps": 0,
            "log_every": 1,
            "device": "cpu",
            "loggers": ["tensorboard", "wandb"],
        },
        "eval": {"device": "cpu", "executed_steps": 2},
    }
    path = tmp_path / "toy.yaml"
    path.write_text(yaml.safe_dump(experiment, sort_keys=False))
    run = tmp_path / "run"
    assert main(["train", str(path), "--out", str(run), "--no-progress"]) == 0
    assert main(["eval", str(run), "--videos", "2", "--no-progress"]) == 0
    summary = json.loads((run / "eval" / "summary.json").read_text())
    records = [json.loads(line) for line in (run / "eval" / "episodes.jsonl").read_text().splitlines()]
    successes = sum(r["success"] for r in records)
    assert len(records) == len(SEEDS) and summary["tasks"][TASK]["split"] == "unseen"
    videos = sorted((run / "eval" / "videos").glob("*.mp4"))
    assert [v.name for v in videos] == sorted(f"{TASK}_seed{s}.mp4" for s in SEEDS[:2])
    first_video = run / "eval" / "videos" / f"{TASK}_seed{SEEDS[0]}.mp4"
    with av.open(str(first_video)) as container:
        frames = sum(1 for _ in container.decode(video=0))

    expected = {
        f"eval/unseen/{TASK}/success_rate": successes / len(SEEDS),
        "eval/unseen/success_rate": successes / len(SEEDS),
        "eval/success_rate": successes / len(SEEDS),
    }
    events = tensorboard_events(run / "tensorboard")  # training and evaluation share the folder
    assert "loss" in events.Tags()["scalars"]
    for tag, value in expected.items():
        (event,) = events.Scalars(tag)
        assert event.step == 2 and math.isclose(event.value, value, rel_tol=1e-6), tag
    (image,) = events.Images(f"eval/unseen/{TASK}/video")  # one video of the task: its first episode's
    gif = Image.open(io.BytesIO(image.encoded_image_string))
    assert image.step == 2 and gif.format == "GIF" and gif.n_frames == frames

    runs = {r["job_type"]: r for r in wandb_run(run).values()}
    assert set(runs) == {"train", "eval"} and runs["eval"]["group"] == runs["train"]["group"] == "toy"
    evaluation = runs["eval"]
    assert evaluation["config"]["eval"]["videos_per_task"] == 2 and evaluation["config"]["name"] == "toy"
    (row,) = evaluation["history"]
    assert row["_step"] == 2
    for tag, value in expected.items():
        assert math.isclose(row[tag], value, rel_tol=1e-12), tag
    assert row[f"eval/unseen/{TASK}/video/_type"] == "video-file"

    # a rerun with nothing left to evaluate logs nothing again
    assert main(["eval", str(run), "--videos", "2", "--no-progress"]) == 0
    assert len(tensorboard_events(run / "tensorboard").Scalars("eval/success_rate")) == 1
    assert len(wandb_run(run)) == 2
