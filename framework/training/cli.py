"""``dcvla train`` and ``dcvla pretrain laq | uniskill-isd``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from framework.core.cli import SubParsers, add_command, add_group
from framework.core.errors import InvalidInputError
from framework.rundir.trackers import TRACKERS


def _select_runs(runs: list, wanted: str | None, source: str) -> list:
    if wanted is None:
        if len(runs) > 1:
            names = "\n  ".join(r.name for r in runs)
            raise InvalidInputError(
                f"{source} declares a grid of {len(runs)} runs; pick one with --run NAME:\n  {names}"
            )
        return runs
    chosen = [r for r in runs if r.name == wanted]
    if not chosen:
        from framework.core.errors import did_you_mean

        raise InvalidInputError(
            f"{source}: no run named {wanted!r}{did_you_mean(wanted, [r.name for r in runs])}"
        )
    return chosen


def _cmd_train(args: argparse.Namespace) -> int:
    from framework.config.loader import load_experiment
    from framework.rundir.layout import rerun_command
    from framework.training.loop import train

    runs = _select_runs(load_experiment(args.file, args.set), args.run, args.file)
    run = runs[0]
    run_dir = Path(args.out) if args.out else Path(run.config.output_dir) / run.name
    command = rerun_command(run_dir)
    result = train(run, run_dir, resume=args.resume, command=command, progress=not args.no_progress)
    loss = "n/a" if result.final_loss is None else f"{result.final_loss:.4f}"
    print(
        f"finished {run.name}: {result.step} steps, final loss {loss}\n"
        f"  run directory: {result.run_dir}\n  checkpoint:    {result.checkpoint}"
    )
    return 0


def _pretrain_options(args: argparse.Namespace) -> dict[str, Any]:
    """The options a resumed pretraining run must repeat (all but --steps, --resume and the display ones)."""
    skip = {"func", "verbose", "command", "pretrain_command", "out", "resume", "steps", "no_progress"}
    skip |= {"checkpoint_every", "loggers"}
    return {k: v for k, v in sorted(vars(args).items()) if k not in skip}


def _check_pretrain_args(args: argparse.Namespace, spacing: str) -> None:
    """Reject non-positive --steps, spacing, --batch-size and --checkpoint-every."""
    for name in ("steps", spacing, "batch_size", "checkpoint_every"):
        if getattr(args, name) < 1:
            raise InvalidInputError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")


def _pick_camera(dataset: Any, root: str, camera: str | None, spacing: int, flag: str) -> str:
    """The camera to read from ``dataset`` (checked), with at least one episode longer than ``spacing``."""
    from framework.core.errors import did_you_mean

    cameras = dataset.camera_keys
    if not cameras:
        raise InvalidInputError(f"{root}: the dataset has no camera feature")
    camera = camera or cameras[0]
    if camera not in cameras:
        raise InvalidInputError(f"{root}: no camera {camera!r}{did_you_mean(camera, cameras)}")
    if not any(ep.length > spacing for ep in dataset.episodes):
        raise InvalidInputError(f"{root}: no episode is longer than {flag} {spacing} frames")
    return camera


def _cmd_pretrain_laq(args: argparse.Namespace) -> int:
    import torch
    from tqdm.auto import tqdm

    from backbones.lapa.config import LAQConfig
    from backbones.lapa.train import laq_optimizer, train_laq
    from framework.data.dataset import open_dataset
    from framework.training.pretrain import FramePairSampler, PretrainRun

    _check_pretrain_args(args, "offset")
    dataset = open_dataset(args.dataset)
    camera = _pick_camera(dataset, args.dataset, args.camera, args.offset, "--offset")
    out = Path(args.out) if args.out else Path("outputs") / f"lapa_laq_{args.size}"
    torch.manual_seed(args.seed)
    model = LAQConfig(size=args.size).build()
    sampler = FramePairSampler(dataset, camera, args.offset, args.batch_size, args.seed)
    optimizer = laq_optimizer(model, args.lr)
    options = {**_pretrain_options(args), "dataset": str(Path(args.dataset).resolve()), "camera": camera}
    run = PretrainRun(
        out,
        options,
        {"laq": model},
        optimizer,
        [sampler],
        args.checkpoint_every,
        resume=args.resume,
        loggers=args.loggers,
    )
    losses: list[float] = []
    bar = tqdm(total=args.steps, initial=run.start_step, desc="LAQ", unit="step", disable=args.no_progress)
    with bar:

        def train(on_step: Any) -> None:
            def each(step: int, loss: float) -> None:
                losses.append(loss)
                bar.update(1)
                bar.set_postfix(recon=f"{loss:.4f}")
                on_step(step, {"loss/recon": loss})

            train_laq(
                model, sampler, args.steps, on_step=each, optimizer=optimizer, start_step=run.start_step
            )

        run.run(train, args.steps)
    weights = run.write_weights(lambda path: model.save(path, size=args.size))
    final = f"final recon loss {losses[-1]:.4f}" if losses else "nothing left to train"
    print(
        f"trained LAQ ({args.size}) on {camera} pairs {args.offset} frames apart for {args.steps} steps "
        f"(from step {run.start_step}), {final}\n  wrote {weights}"
    )
    return 0


def _cmd_pretrain_isd(args: argparse.Namespace) -> int:
    import itertools

    import torch
    from safetensors.torch import save_file
    from tqdm.auto import tqdm

    from backbones.uniskill.config import ISDConfig
    from backbones.uniskill.fsd import FuturePredictor, fsd_optimizer, train_isd_fsd
    from backbones.uniskill.isd import build_isd
    from framework.data.dataset import open_dataset
    from framework.training.pretrain import FramePairSampler, PretrainRun

    _check_pretrain_args(args, "interval")
    samplers, cameras = [], []
    for i, root in enumerate(args.datasets):
        dataset = open_dataset(root)
        camera = _pick_camera(dataset, root, args.camera, args.interval, "--interval")
        cameras.append(camera)
        samplers.append(FramePairSampler(dataset, camera, args.interval, args.batch_size, args.seed + i))
    out = Path(args.out) if args.out else Path("outputs") / f"uniskill_isd_{args.size}"
    torch.manual_seed(args.seed)
    isd = build_isd(
        ISDConfig(
            size=args.size,
            pretrained=args.isd_pretrained,
            depth_pretrained=args.depth_pretrained,
            rgb_pretrained=args.rgb_pretrained,
            frozen=False,
        )
    )
    predictor = FuturePredictor(isd.out_dim, resolution=args.resolution)
    optimizer = fsd_optimizer(isd, predictor, args.lr)
    options = {
        **_pretrain_options(args),
        "datasets": [str(Path(root).resolve()) for root in args.datasets],
        "cameras": cameras,
    }
    modules = {"isd": isd, "predictor": predictor}
    run = PretrainRun(
        out,
        options,
        modules,
        optimizer,
        samplers,
        args.checkpoint_every,
        resume=args.resume,
        loggers=args.loggers,
    )
    # datasets take turns, one batch each, counted from step 0 so a resumed run continues the rotation
    turns = itertools.islice(itertools.cycle(samplers), run.start_step % len(samplers), None)
    pairs = (next(s) for s in turns)
    losses: list[float] = []
    bar = tqdm(
        total=args.steps, initial=run.start_step, desc="ISD/FSD", unit="step", disable=args.no_progress
    )
    with bar:

        def train(on_step: Any) -> None:
            def each(step: int, loss: float) -> None:
                losses.append(loss)
                bar.update(1)
                bar.set_postfix(mse=f"{loss:.5f}")
                on_step(step + 1, {"loss/fsd_mse": loss})

            train_isd_fsd(
                isd,
                predictor,
                pairs,
                args.steps,
                lr=args.lr,
                on_step=each,
                optimizer=optimizer,
                start_step=run.start_step,
            )

        run.run(train, args.steps)
    state = {k: v.detach().contiguous().cpu() for k, v in isd.state_dict().items()}
    weights = run.write_weights(lambda path: save_file(state, str(path)))
    change = f"pixel MSE {losses[0]:.5f} -> {losses[-1]:.5f}" if losses else "nothing left to train"
    print(
        f"trained the UniSkill ISD ({args.size}) with the FSD objective on {len(samplers)} dataset(s), "
        f"pairs {args.interval} frames apart, for {args.steps} steps (from step {run.start_step}): "
        f"{change}\n  wrote {weights}"
    )
    return 0


def _add_run_dir_args(p: argparse.ArgumentParser, default: str) -> None:
    """A pretrain command's --out (run directory), --checkpoint-every, --resume, --no-progress, --loggers."""
    p.add_argument(
        "--out", help=f"run directory: model.safetensors, checkpoints/, metrics.jsonl (default: {default})"
    )
    p.add_argument("--checkpoint-every", type=int, default=500, help="steps between checkpoints")
    p.add_argument(
        "--resume", action="store_true", help="continue from the run directory's latest checkpoint"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--loggers",
        nargs="+",
        choices=TRACKERS,
        default=["jsonl"],
        help="experiment trackers (jsonl always; tensorboard, wandb: pip install 'dcvla[track]'; "
        "docs/training.md)",
    )


def add_train_command(parent: SubParsers) -> None:
    """``dcvla train FILE``."""
    p = add_command(parent, "train", help="train one run of an experiment file")
    p.add_argument("file", help="experiment file (YAML)")
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override, e.g. train.lr=3e-4"
    )
    p.add_argument("--out", help="run directory (default: OUTPUT_DIR/RUN_NAME)")
    p.add_argument(
        "--run",
        "--grid-run",  # the spelling after `torchrun ... -m framework.cli` (torchrun takes --run as its own)
        dest="run",
        help="which run of a grid file to train (see: dcvla validate FILE)",
    )
    p.add_argument(
        "--resume", action="store_true", help="continue from the run directory's latest checkpoint"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)


def add_pretrain_command(parent: SubParsers) -> None:
    """``dcvla pretrain laq | uniskill-isd``."""
    pretrain = add_group(parent, "pretrain", help="pretrain auxiliary networks", dest="pretrain_command")
    p = add_command(
        pretrain,
        "laq",
        aliases=("lapa-laq",),
        help="train the LAPA latent action quantizer on frame pairs (o_t, o_{t+K}) of a dataset",
    )
    p.add_argument("dataset", help="LeRobot v3.0 dataset root")
    p.add_argument("--steps", type=int, default=1000, help="optimizer steps (official LAQ: 100,000)")
    p.add_argument("--offset", type=int, default=30, help="frames between o_t and o_{t+K} (official: 30)")
    p.add_argument("--size", choices=["tiny", "full"], default="full", help="LAQ preset")
    p.add_argument("--camera", help="camera feature (default: the dataset's first camera)")
    p.add_argument("--batch-size", type=int, default=64, help="frame pairs per step (official: 64)")
    p.add_argument("--lr", type=float, default=1e-4, help="AdamW learning rate (official: 1e-4)")
    p.add_argument("--seed", type=int, default=0, help="initialization and pair-sampling seed")
    _add_run_dir_args(p, "outputs/lapa_laq_SIZE")
    p.set_defaults(func=_cmd_pretrain_laq)
    p = add_command(
        pretrain,
        "uniskill-isd",
        help="train the UniSkill ISD with a small future-frame predictor on frame pairs (o_t, o_t+k)",
    )
    p.add_argument("datasets", nargs="+", help="LeRobot v3.0 dataset roots (batches alternate between them)")
    p.add_argument("--steps", type=int, default=1000, help="optimizer steps")
    p.add_argument("--interval", type=int, default=20, help="k, frames between o_t and o_t+k (paper: 20)")
    p.add_argument("--size", choices=["tiny", "full"], default="full", help="ISD preset")
    p.add_argument("--camera", help="camera feature (default: each dataset's first camera)")
    p.add_argument("--batch-size", type=int, default=32, help="frame pairs per step (official: 32)")
    p.add_argument("--lr", type=float, default=1e-4, help="AdamW learning rate (official: 1e-4)")
    p.add_argument("--resolution", type=int, default=64, help="predictor frame side (multiple of 8)")
    p.add_argument(
        "--depth-pretrained",
        metavar="DIR",
        help="local HF dir of depth-anything/Depth-Anything-V2-Small-hf (frozen depth model; default random)",
    )
    p.add_argument(
        "--rgb-pretrained",
        metavar="DIR",
        help="local HF dir of an ImageNet ResNet-18, e.g. microsoft/resnet-18 (RGB trunk; default: random)",
    )
    p.add_argument(
        "--isd-pretrained",
        metavar="FILE",
        help="start from these ISD weights (the official idm.pth or an earlier run's model.safetensors)",
    )
    p.add_argument("--seed", type=int, default=0, help="initialization and pair-sampling seed")
    _add_run_dir_args(p, "outputs/uniskill_isd_SIZE")
    p.set_defaults(func=_cmd_pretrain_isd)
