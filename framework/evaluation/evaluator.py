"""``evaluate(run_dir)``: roll a trained run out on its benchmark's evaluation seeds (``dcvla eval``).

Generic over benchmarks: the run's :class:`~framework.core.benchmark.Benchmark` (``data.benchmark``, or the
one whose manifest lies beside ``data.dataset``) gives the episodes, their demos and the environment.

Files (``RUN_DIR/eval``): ``settings.json`` (what the records depend on), ``episodes.jsonl`` (one record per
finished episode: ``task, seed, seed_index, demos, success, steps, wall_s, failure``), ``summary.json``
(:mod:`framework.evaluation.records`), ``videos/<task>_seed<seed>.mp4``. A rerun with the same settings
resumes: only episodes without a record run. A SIGTERM stops the evaluation between chunks, with the
finished episodes recorded and the ones in flight dropped
(:class:`~framework.core.errors.EvaluationInterrupted`, exit code 143). Each episode's policy noise is
seeded from (its seed, its task, ``eval.seed``), so the records do not depend on the number of workers or
on interruptions.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from framework.config.schema import EvalConfig
from framework.core.benchmark import benchmark_for
from framework.core.device import resolve_auto_device
from framework.core.errors import EvaluationInterrupted, InvalidInputError
from framework.core.signals import StopFlag, signals_to_flag
from framework.evaluation import records as rec
from framework.rundir.layout import CONFIG_FILE

if TYPE_CHECKING:
    from framework.evaluation.demos import DemoSource
    from framework.evaluation.rollout import EpisodeResult
    from framework.inference import BatchedPolicy

log = logging.getLogger(__name__)

STOP_DOING = "stopping the evaluation (finished episodes are recorded; a rerun resumes)"


def merge_eval_config(base: EvalConfig, overrides: EvalConfig | None) -> EvalConfig:
    """``base`` with the fields ``overrides`` sets explicitly (its ``model_fields_set``) replaced."""
    if overrides is None:
        return base
    return base.model_copy(update={k: getattr(overrides, k) for k in overrides.model_fields_set})


def evaluate(
    run_dir: str | Path,
    overrides: EvalConfig | None = None,
    progress: bool = True,
    overwrite: bool = False,
    make_env: Callable[..., Any] | None = None,
    on_record: Callable[[dict[str, Any]], None] | None = None,
    policy: BatchedPolicy | None = None,
    checkpoint: int | None = None,
    swapped_demos: bool = False,
) -> dict[str, Any]:
    """Evaluate the latest checkpoint of ``run_dir`` on the evaluation episodes of its benchmark.

    Args:
        run_dir: A ``dcvla train`` run directory (``config.yaml``, checkpoints).
        overrides: Evaluation settings taking precedence over the run's ``eval:`` block (only the fields
            set explicitly on it, e.g. ``EvalConfig(episodes=2)``).
        progress: Show a progress bar over episodes.
        overwrite: Discard a previous evaluation with other settings instead of refusing.
        make_env: ``make_env(task, cameras, image_size)`` environment factory (None: the benchmark's
            ``env_factory()``); must be picklable (a module-level function) for several workers.
        on_record: Called with each record after it is written (e.g. to report progress elsewhere).
        policy: A policy already loaded, with the checkpoint ``meta`` of :meth:`BatchedPolicy.from_run`
            (``step``, ``cameras``, ``state_dim``, ``action_dim``; None: the run's latest checkpoint).
        checkpoint: Evaluate this step's checkpoint (``checkpoints/step_XXXXXXXX``) into
            ``RUN_DIR/eval_checkpoints/step_XXXXXXXX`` instead of the latest into ``RUN_DIR/eval`` (learning
            curves; the tables read ``eval``).
        swapped_demos: Condition every episode on another episode's demo
            (:func:`framework.evaluation.demos.swap_demos`) and record into ``eval_swapped_demos``
            (``dcvla analyze demo-use`` compares it with ``eval``).

    Returns:
        The summary (also ``RUN_DIR/eval/summary.json``).

    Raises:
        InvalidInputError: No run, no benchmark, settings that differ from a recorded evaluation, cameras /
            image size / state or action size the benchmark's env does not match, ``executed_steps > H``.
        EvaluationInterrupted: SIGTERM arrived; the finished episodes are recorded (``summary.json`` says
            ``complete: false``) and a rerun resumes.
    """
    from tqdm.auto import tqdm

    from framework.config.loader import load_experiment
    from framework.data.demo_cache import default_cache_dir
    from framework.evaluation.demos import DemoSource
    from framework.evaluation.rollout import Rollouts
    from framework.inference import BatchedPolicy

    run_dir = Path(run_dir)
    if not (run_dir / CONFIG_FILE).is_file():
        raise InvalidInputError(
            f"{run_dir}: not a run directory (no config.yaml); train one with dcvla train"
        )
    (run,) = load_experiment(run_dir / CONFIG_FILE)
    config = run.config
    cfg = merge_eval_config(config.eval, overrides)
    data = config.data
    demos = cfg.demos or (data.benchmark.demos if data.benchmark is not None else "cross")
    bench = benchmark_for(data.benchmark, data.dataset)
    external = bench.external_evaluation(run_dir, cfg.executed_steps, cfg.episodes)
    if external:
        raise InvalidInputError(
            f"{run_dir}: the {bench.config.type} benchmark's episodes run in its own environment, not in "
            "dcvla eval; evaluate with\n  " + "\n  ".join(external)
        )
    cache = (
        (Path(data.demo_cache_dir) if data.demo_cache_dir else default_cache_dir())
        if data.cache_demo_features
        else None
    )
    source_path = run_dir if checkpoint is None else _checkpoint_path(run_dir, checkpoint)
    eval_dir = rec.eval_dir_of(run_dir, checkpoint, swapped_demos)
    if policy is None:
        policy = BatchedPolicy.from_run(
            source_path, resolve_auto_device(cfg.device), seed=cfg.seed, demo_cache_dir=cache
        )
    meta = policy.meta
    if cfg.executed_steps > policy.action_horizon:
        raise InvalidInputError(
            f"eval.executed_steps: {cfg.executed_steps} exceeds the policy's action horizon "
            f"H = {policy.action_horizon} (actions per chunk); use at most {policy.action_horizon}"
        )
    cameras = bench.env_cameras(meta["cameras"], run_dir)
    bench.check_training_data(Path(meta.get("dataset", data.dataset)), meta["cameras"])
    episodes = bench.eval_episodes(
        demos, cfg.tasks, cfg.episodes, cfg.max_steps, cfg.seed, cfg.videos_per_task, cfg.split
    )
    if swapped_demos:
        from framework.evaluation.demos import swap_demos

        episodes = swap_demos(episodes, cfg.seed)
    tasks = list(dict.fromkeys(e.task for e in episodes))
    splits = {e.task: e.split for e in episodes}
    settings = {
        "checkpoint_step": int(meta["step"]),
        "demos": demos,
        "split": cfg.split,
        "tasks": tasks,
        "episodes": cfg.episodes,
        "executed_steps": cfg.executed_steps,
        "max_steps": cfg.max_steps,
        "seed": cfg.seed,
        **({"swapped_demos": True} if swapped_demos else {}),
    }
    source = DemoSource(
        policy.policy.method.data_requirements(),
        bench.eval_demo_root(demos),
        bench.training_pairs(demos),
        data.demo_cameras,
    )
    rec.check_settings(eval_dir, settings, overwrite)
    wanted = {e.key for e in episodes}
    done = [r for r in rec.read_records(eval_dir / rec.EPISODES) if (r["task"], r["seed_index"]) in wanted]
    finished = {(r["task"], r["seed_index"]) for r in done}
    todo = [e for e in episodes if e.key not in finished]
    if make_env is None:
        make_env = bench.env_factory()
    rollouts = Rollouts(
        policy,
        source,
        cameras,
        bench.image_size,
        cfg.workers,
        cfg.executed_steps,
        cfg.draw_traces,
        make_env,
        int(meta["state_dim"]),
        int(meta["action_dim"]),
    )
    writer = rec.RecordWriter(eval_dir / rec.EPISODES)
    bar = tqdm(total=len(episodes), initial=len(done), desc="eval episodes", unit="ep", disable=not progress)

    def on_done(result: EpisodeResult) -> None:
        if result.frames is not None:
            _write_video(eval_dir, result, cameras, source, bench.fps)
        record = {
            "task": result.episode.task,
            "seed": result.episode.seed,
            "seed_index": result.episode.seed_index,
            "split": result.episode.split,
            "demos": demos,
            "success": result.success,
            "steps": result.steps,
            "wall_s": round(result.wall_s, 3),
            "failure": result.failure,
        }
        writer.write(record)
        done.append(record)
        bar.update(1)
        bar.set_postfix(successes=sum(bool(r["success"]) for r in done))
        if on_record is not None:
            on_record(record)

    started = time.perf_counter()
    try:
        # SIGTERM (SLURM's time limit, pkill) stops the loop between chunks; the env workers ignore it, as
        # their death would read as a failed episode. Handlers go in the main thread only.
        with (
            signals_to_flag(STOP_DOING, signals=(signal.SIGTERM,))
            if threading.current_thread() is threading.main_thread()
            else contextlib.nullcontext(StopFlag(STOP_DOING))
        ) as sigterm:
            finished_all = rollouts.run(todo, on_done, stop=lambda: sigterm.signum is not None)
    finally:
        writer.close()
        bar.close()
        complete = {(r["task"], r["seed_index"]) for r in done} >= wanted
        summary = rec.summarize(run_dir, settings, tasks, done, complete, splits)
        rec.write_summary(eval_dir, summary)
    if not finished_all:  # `done` holds this evaluation's records only (loaded for `wanted`, then its own)
        raise EvaluationInterrupted(sigterm.signum, len(done), len(wanted), eval_dir / rec.EPISODES)
    if todo and summary["complete"]:
        _track(run_dir, run.name, config, cfg, summary, episodes, eval_dir, bench.fps)
    elapsed = time.perf_counter() - started
    if todo and elapsed > 0:
        log.info(
            "evaluated %d episode(s) in %.1f s with %d worker(s): %.2f episodes/min, %.1f control steps/s",
            len(todo),
            elapsed,
            cfg.workers,
            60 * len(todo) / elapsed,
            rollouts.control_steps / elapsed,
        )
    return summary


def _track(
    run_dir: Path,
    name: str,
    config: Any,
    cfg: EvalConfig,
    summary: dict[str, Any],
    episodes: list[Any],
    eval_dir: Path,
    fps: int,
) -> None:
    """Log a finished evaluation to the run's trackers (``train.loggers`` but jsonl) at its checkpoint step.

    Scalars ``PREFIX/success_rate``, ``PREFIX/SPLIT/success_rate`` and ``PREFIX/SPLIT/TASK/success_rate``
    (PREFIX: ``eval``, or ``eval_swapped_demos``), the config with these evaluation settings, and each
    task's first rollout video (``PREFIX/SPLIT/TASK/video``) when videos were written.
    """
    import yaml

    from framework.config.loader import dump_config
    from framework.rundir.trackers import build_trackers

    if not [n for n in config.train.loggers if n != "jsonl"]:
        return
    prefix = "eval_swapped_demos" if eval_dir.name == "eval_swapped_demos" else "eval"
    step = int(summary["checkpoint_step"])
    scalars: dict[str, float | None] = {}
    for split, pooled in summary["splits"].items():
        scalars[f"{prefix}/{split}/success_rate"] = pooled["success_rate"]
    for task, entry in summary["tasks"].items():
        scalars[f"{prefix}/{entry['split']}/{task}/success_rate"] = entry["success_rate"]
    episodes_run = summary["episodes"]
    scalars[f"{prefix}/success_rate"] = summary["successes"] / episodes_run if episodes_run else None
    resolved = {**yaml.safe_load(dump_config(config)), "eval": cfg.model_dump(mode="json")}
    with build_trackers(config.train.loggers, run_dir, name, "eval", metrics_file=None) as trackers:
        trackers.log_hparams(resolved)
        trackers.log_scalars(step, scalars)
        logged: set[str] = set()
        for episode in episodes:
            video = eval_dir / rec.VIDEOS / f"{episode.task}_seed{episode.seed}.mp4"
            if episode.task not in logged and video.is_file():
                split = summary["tasks"][episode.task]["split"]
                trackers.log_video(f"{prefix}/{split}/{episode.task}/video", video, step, fps)
                logged.add(episode.task)


def _checkpoint_path(run_dir: Path, step: int) -> Path:
    """The directory of checkpoint ``step`` of a run.

    Raises:
        InvalidInputError: The run has no checkpoint of that step (the message lists those it has).
    """
    from framework.rundir.checkpoint import checkpoint_dir

    name = f"step_{int(step):08d}"
    path = checkpoint_dir(run_dir) / name
    if not path.is_dir():
        have = sorted(int(p.name[5:]) for p in checkpoint_dir(run_dir).glob("step_*") if p.name[5:].isdigit())
        raise InvalidInputError(
            f"--checkpoint {step}: {path} does not exist; the run keeps the checkpoints of steps "
            f"{', '.join(map(str, have)) or '(none)'} (train.keep_checkpoints keeps more)"
        )
    return path


def _write_video(
    eval_dir: Path, result: EpisodeResult, cameras: tuple[str, ...], source: DemoSource, fps: int
) -> None:
    """``videos/<task>_seed<seed>.mp4`` of a recorded episode (written before its record)."""
    from framework.evaluation.demos import episode_names
    from framework.evaluation.videos import compose_frames, write_video

    demo = source.raw_frames(result.episode.demo_episode, episode_names(result.episode))
    frames = compose_frames(result.frames, cameras, demo, result.traces, result.success, result.failure)
    path = eval_dir / rec.VIDEOS / f"{result.episode.task}_seed{result.episode.seed}.mp4"
    write_video(path, frames, fps)
