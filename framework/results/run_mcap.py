"""``dcvla data export-mcap``: a dataset episode, or a run's dataset episode with the run's predicted traces.

The MCAP writing itself is :mod:`framework.data.mcap_io.exporter` (data only); this module adds what needs
a trained run: its config (which dataset, which demos) and its policy, rolled open loop over the recorded
episode to predict the 2-D traces it would draw (:func:`predict_traces`).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from framework.core.cli import SubParsers, add_command
from framework.core.errors import InvalidInputError
from framework.data.mcap_io.exporter import EpisodeSource, export_mcap


def episode_demo(config: Any, source: EpisodeSource, policy: Any) -> tuple[Any, bool]:
    """The demo the method trained with for this episode: (frames or None, whether traces can be asked).

    Its camera is training's: the ``data.demo_cameras`` camera of the episode's task, else the default.
    """
    from framework.data.demo_cameras import episode_names
    from framework.data.demos import DemoProcessor
    from framework.data.lerobot_v3 import LeRobotV3Dataset
    from framework.data.samples import pair_episodes

    requirements = policy.policy.method.data_requirements()
    processor = DemoProcessor.for_method(requirements, config.data.demo_cameras)
    if processor.mode != "uniform":
        return None, requirements.demo_pair is None  # demo-pair methods (UniSkill) predict no traces
    demo = LeRobotV3Dataset(config.data.demo_dataset) if config.data.demo_dataset else None
    dataset, episode = pair_episodes(source.dataset, demo, [source.episode])[source.episode]
    camera = processor.camera_of(dataset, names=episode_names(source.dataset, source.episode))
    return processor.from_dataset(dataset, episode, camera), True


def predict_traces(
    run_dir: Path, config: Any, source: EpisodeSource, device: str, every: int
) -> dict[str, np.ndarray]:
    """The run's predicted traces of every frame: ``{camera short name: (T, N, 2)}`` (NaN: not visible).

    The policy sees frame t's cameras and state (open loop over the recorded episode); with ``every`` > 1
    it predicts at frames 0, every, 2 every, ... and each prediction is held until the next one. Empty
    when the method predicts no 2-D traces.

    Args:
        run_dir: The run directory.
        config: Its experiment config (``config.yaml``).
        source: The episode of the run's dataset.
        device: Where the policy runs.
        every: Frames between predictions.
    """
    from framework.inference import BatchedPolicy

    policy = BatchedPolicy.from_run(run_dir, device=device)
    demo, can = episode_demo(config, source, policy)
    if not can:
        return {}
    cams = list(policy.meta["cameras"])
    ds, ep = source.dataset, source.episode
    frames = np.stack([ds.read_frames(c, ep, np.arange(source.length)) for c in cams], axis=1)
    states = ds.read_columns(ep, [policy.state_key])[policy.state_key]
    session = policy.start(source.task, demo_frames=demo, episode_length=source.length)
    out: dict[str, np.ndarray] = {}
    for t in range(0, source.length, every):
        images = frames[t].transpose(0, 3, 1, 2)[None]
        _, traces = policy.predict([session], images, states[t][None], executed=[every], return_traces=True)
        if traces[0] is None:
            return {}
        for cam, points in traces[0].items():
            held = out.setdefault(cam, np.full((source.length, *points.shape), np.nan, np.float32))
            held[t : t + every] = points
    return out


def export_episode(
    path: str | Path,
    out: str | Path,
    episode: int = 0,
    device: str = "cpu",
    trace_every: int = 1,
    jpeg_quality: int = 90,
) -> dict[str, Any]:
    """Export one episode of a dataset, or of a run's dataset with the run's predicted traces, to MCAP.

    Args:
        path: A LeRobot v3.0 dataset or a run directory (its ``config.yaml`` names the dataset).
        out: The ``.mcap`` file to write (replaced atomically).
        episode: Episode index.
        device: Where a run's policy predicts traces.
        trace_every: Predict traces every this many frames (run directories).
        jpeg_quality: JPEG quality of the camera frames (1-100).

    Returns:
        ``{"out", "messages": {topic: count}, "predicted_traces": bool}``.

    Raises:
        InvalidInputError: ``path`` is neither, or ``trace_every`` < 1.
    """
    if trace_every < 1:
        raise InvalidInputError(f"--trace-every must be >= 1, got {trace_every}")
    path = Path(path)
    if (path / "config.yaml").is_file():
        from framework.config.loader import load_experiment

        (run,) = load_experiment(path / "config.yaml")
        source = EpisodeSource(Path(run.config.data.dataset), episode)
        predicted = predict_traces(path, run.config, source, device, trace_every)
        return export_mcap(source, out, predicted, {"run": str(path)}, jpeg_quality)
    if (path / "meta" / "info.json").is_file():
        return export_mcap(EpisodeSource(path, episode), out, jpeg_quality=jpeg_quality)
    raise InvalidInputError(
        f"{path}: neither a run directory (config.yaml) nor a LeRobot v3.0 dataset (meta/info.json)"
    )


def _cmd_export(args: argparse.Namespace) -> int:
    result = export_episode(
        Path(args.source), Path(args.out), args.episode, device=args.device, trace_every=args.trace_every
    )
    total = sum(result["messages"].values())
    traces = " with predicted traces" if result["predicted_traces"] else ""
    print(f"wrote {result['out']}: {total} messages on {len(result['messages'])} topics{traces}")
    return 0


def add_export_mcap_command(parent: SubParsers) -> None:
    """``dcvla data export-mcap SOURCE --out FILE``."""
    p = add_command(
        parent,
        "export-mcap",
        help="one episode of a dataset or a run (with predicted traces) -> an MCAP file for Foxglove",
    )
    p.add_argument("source", help="a run directory (config.yaml) or a LeRobot v3.0 dataset")
    p.add_argument("--out", required=True, help="the .mcap file to write")
    p.add_argument("--episode", type=int, default=0, help="episode index (default 0)")
    p.add_argument("--device", default="cpu", help="where a run's policy predicts traces (default cpu)")
    p.add_argument("--trace-every", type=int, default=1, help="predict traces every N frames (default 1)")
    p.set_defaults(func=_cmd_export)
