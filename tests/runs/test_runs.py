"""``dcvla run``: grid plans, dry runs of the paper's tables, the local executor's failure handling."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from framework.cli import main
from framework.runs import execute
from framework.runs.plan import RunJob, job_state, plan_runs

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


def test_table1_dry_run_lists_16_runs_with_their_commands(capsys) -> None:
    assert main(["run", str(EXPERIMENTS / "table1.yaml"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    runs = [line.split("] ", 1)[1] for line in out.splitlines() if line.strip().startswith("[")]
    assert len(runs) == 16 and len(set(runs)) == 16
    for method in ("vid2robot", "uniskill", "vivla", "seetraceact"):
        for split in ("category_balanced", "precision_sensitive"):
            for demos in ("same", "cross"):
                assert f"table1/method={method},split={split},demos={demos}" in runs
    assert out.count("dcvla train ") == 16 and out.count("dcvla eval ") == 16


def test_ablation_file_lists_the_table2_rows(capsys) -> None:
    runs, jobs = plan_runs(EXPERIMENTS / "table2_ablations.yaml")
    rows = {run.labels["row"] for run in runs}
    assert rows == {"no_demo", "no_trace", "no_validity_head", "siglip_encoder", "trace_3d", "full"}
    assert {run.labels["split"] for run in runs} == {"category_balanced", "precision_sensitive"}
    assert all(run.config.eval.demos == "cross" for run in runs) and len(jobs) == 12
    by_row = {run.labels["row"]: run.config.method for run in runs}
    assert by_row["no_trace"].trace == "none" and by_row["trace_3d"].trace == "3d"
    assert by_row["no_validity_head"].validity_head is False
    assert by_row["siglip_encoder"].video_encoder == "siglip" and by_row["no_demo"].type == "no_demo"


def test_table1_same_embodiment_vid2robot_runs_drop_vvcl() -> None:
    runs, _ = plan_runs(EXPERIMENTS / "table1.yaml")
    vid2robot = [r for r in runs if r.labels["method"] == "vid2robot"]
    assert {(r.labels["demos"], r.config.method.vvcl) for r in vid2robot} == {
        ("same", False),
        ("cross", True),
    }


def _job(tmp_path: Path, name: str, code: int) -> RunJob:
    script = f"import sys; print('hello from {name}'); sys.exit({code})"
    return RunJob(name, tmp_path / name, ("-c", script), ("-c", f"print('eval {name}')"))


def test_local_executor_goes_on_past_a_failed_run_and_reports_its_log(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(execute, "python_argv", lambda argv: [sys.executable, *argv])
    jobs = [_job(tmp_path, "bad", 3), _job(tmp_path, "good", 0)]
    seen = []
    results = execute.run_local(jobs, parallel=2, on_done=seen.append)
    assert [r.name for r in results] == ["bad", "good"] and len(seen) == 2
    bad, good = results
    assert not bad.ok and bad.stage == "train" and bad.returncode == 3
    assert good.ok and good.stage == "eval"
    assert "hello from bad" in Path(bad.log_path).read_text()
    assert "eval bad" not in Path(bad.log_path).read_text()  # a failed training is not evaluated
    assert "eval good" in (tmp_path / "good" / "run.log").read_text()


def test_job_state_follows_status_and_summary(tmp_path) -> None:
    job = _job(tmp_path, "r", 0)
    assert job_state(job) == "new"
    job.run_dir.mkdir()
    (job.run_dir / "status.json").write_text(json.dumps({"state": "running", "step": 3}))
    assert job_state(job) == "started"
    (job.run_dir / "status.json").write_text(json.dumps({"state": "finished", "step": 9}))
    assert job_state(job) == "trained"
    (job.run_dir / "eval").mkdir()
    (job.run_dir / "eval" / "summary.json").write_text(json.dumps({"complete": False}))
    assert job_state(job) == "trained"
    (job.run_dir / "eval" / "summary.json").write_text(json.dumps({"complete": True}))
    assert job_state(job) == "done"
    strict = RunJob(job.name, job.run_dir, job.train_argv, job.eval_argv, (("demos", "cross"),))
    assert job_state(strict) == "trained"  # evaluated, but not with the file's current settings
    summary = {"complete": True, "settings": {"demos": "cross", "episodes": None}}
    (job.run_dir / "eval" / "summary.json").write_text(json.dumps(summary))
    assert job_state(strict) == "done"


def test_unknown_only_and_bad_jobs_are_refused(capsys) -> None:
    from framework.core.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="--only"):
        from framework.runs.cli import _cmd_run

        args = type(
            "A",
            (),
            {
                "file": str(EXPERIMENTS / "table1.yaml"),
                "set": [],
                "only": ["nope"],
                "jobs": 1,
                "dry_run": True,
                "executor": "local",
            },
        )
        _cmd_run(args)
    assert main(["run", str(EXPERIMENTS / "table1.yaml"), "--jobs", "0"]) == 2


def test_slurm_submission_runs_the_data_job_then_the_array(tmp_path, tiny_datasets, monkeypatch) -> None:
    """The submitit path, on submitit's in-process ``debug`` cluster: data job first, then one job per run."""
    import yaml

    from tests.helpers import write_experiment

    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets)
    raw = yaml.safe_load(exp.read_text())
    raw["grid"] = {"lr": {"train.lr": [1e-3, 3e-4]}}
    exp.write_text(yaml.safe_dump(raw))
    _, jobs = plan_runs(exp)
    monkeypatch.setattr(execute, "python_argv", lambda argv: [sys.executable, "-c", f"print({argv[0]!r})"])
    data_job, array = execute.submit_slurm(
        str(exp), [], jobs, tmp_path / "slurm", 2, {"timeout_min": 5}, cluster="debug"
    )
    assert data_job.result() == [str(tiny_datasets[0])]
    results = [job.result() for job in array]
    assert [r.name for r in results] == [j.name for j in jobs] and all(r.ok for r in results)
    assert "\ntrain\n" in (log := (jobs[0].run_dir / "run.log").read_text()) and "\neval\n" in log


PAPER_SCALE_FILES = [
    "table1.yaml",
    "table2_ablations.yaml",
    "table3_all_tasks.yaml",
    "robocasa_dc/table1.yaml",
    "robocasa_dc/table2_ablations.yaml",
    "robocasa_dc/table3_all_tasks.yaml",
]


@pytest.mark.parametrize("name", PAPER_SCALE_FILES)
def test_paper_scale_files_give_every_frozen_encoder_its_official_weights(name) -> None:
    from framework.runs.plan import random_frozen

    runs, _ = plan_runs(EXPERIMENTS / name)
    assert random_frozen(runs) == {}
    assert not any(run.config.allow_random_frozen for run in runs)
    for run in runs:
        method = run.config.method
        if method.type == "vivla":  # the paper's "open-sourced LAPA" (App. B): LAPA's released LAQ
            assert Path(method.laq_pretrained).name == "laq_openx.pt"
        if method.type == "uniskill":  # the official ISD (App. B), with its depth model
            assert Path(method.isd_pretrained).name == "idm.pth" and method.depth_pretrained


def _unweighted_file(tmp_path: Path, allow: bool) -> Path:
    path = tmp_path / "unweighted.yaml"
    path.write_text(
        f"name: unweighted\nbase: {EXPERIMENTS / '_paper_scale.yaml'}\n"
        f"allow_random_frozen: {str(allow).lower()}\n"
        "method: {type: vivla, laq_pretrained: /models/LAPA/laq_openx.pt}\n"
    )
    return path


def test_run_refuses_a_full_frozen_encoder_without_weights(tmp_path, capsys) -> None:
    from framework.runs.plan import check_frozen_weights

    path = _unweighted_file(tmp_path, allow=False)
    assert main(["run", str(path), "--dry-run"]) == 0  # listed, marked
    assert (
        "RANDOM FROZEN ENCODER (refused): method.encoder_pretrained (V-JEPA 2 ViT-L)"
        in capsys.readouterr().out
    )
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "unweighted: method.encoder_pretrained" in err and "laq_pretrained" not in err
    assert "allow_random_frozen: true" in err
    runs, _ = plan_runs(_unweighted_file(tmp_path, allow=True))
    check_frozen_weights(path, runs)  # allowed: no error


def test_a_killed_training_child_does_not_leave_status_running(tmp_path, monkeypatch) -> None:
    """A train child killed after writing "running" (SIGKILL, as the OOM killer does) is marked "failed"
    with its exit code and log; a status the child recorded itself ("interrupted") is left alone."""
    monkeypatch.setattr(execute, "python_argv", lambda argv: [sys.executable, *argv])

    def child(name: str, state: str, kill: bool) -> RunJob:
        status = json.dumps({"state": state, "step": 5, "message": ""})
        script = (
            "import os, signal, pathlib; "
            f"pathlib.Path({str(tmp_path / name)!r}, 'status.json').write_text({status!r}); "
            + ("os.kill(os.getpid(), signal.SIGKILL)" if kill else "raise SystemExit(143)")
        )
        return RunJob(name, tmp_path / name, ("-c", script), ("-c", "print('eval')"))

    killed, interrupted = child("killed", "running", True), child("interrupted", "interrupted", False)
    result = execute.run_job(killed)
    assert not result.ok and result.stage == "train" and result.returncode == -9
    status = json.loads((killed.run_dir / "status.json").read_text())
    assert status["state"] == "failed" and status["step"] == 5
    assert status["message"] == f"dcvla train exited with code -9 before recording why; see {killed.log_path}"
    assert execute.run_job(interrupted).returncode == 143
    assert json.loads((interrupted.run_dir / "status.json").read_text())["state"] == "interrupted"
