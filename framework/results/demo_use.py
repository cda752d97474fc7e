"""Does a policy use its demonstration? An open-loop probe of its actions' sensitivity to the demo.

For ``N`` held-out states (a frame of a robot episode, its instruction and its paired demo) the policy plans
one action chunk three ways:

* ``a_right``: with the episode's own demo and noise seed 0;
* ``a_noise``: the same demo, noise seed 1;
* ``a_swap``: another episode's demo (of the same instruction where there is one: the same task family,
  another target) and noise seed 1.

The **demo-use ratio** is ``mean ||a_right - a_swap|| / mean ||a_right - a_noise||`` (L2 over the chunk's
``H x A`` values): swapping the demo changes the actions this many times more than resampling the noise
does. A policy that ignores its demo scores ~1 (both changes are the noise's), one that follows it scores
far above 1. The **same-noise demo effect** ``mean ||a_right - a_swap_seed0|| / mean ||a_right - a_noise||``
isolates the demo (exactly 0 when it is ignored).

In closed loop, ``dcvla eval RUN --swapped-demos`` evaluates the run's episodes again, each with another
episode's demo (:func:`framework.evaluation.demos.swap_demos`), and :func:`closed_loop_use` compares the
success with the right and with the swapped demos. :func:`plot_demo_use` draws both (``dcvla analyze
demo-use --out``).

The held-out states are the episodes of the run's dataset it did not train on (``data.episodes`` lists
the trained ones), or, when it trained on all, its episodes themselves (the ratio then measures use of the
demo on seen states).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch

from framework.core.errors import InvalidInputError

if TYPE_CHECKING:
    from matplotlib.figure import Figure


class ChunkPolicy(Protocol):
    """What the probe needs of a policy (:class:`framework.inference.BatchedPolicy` has it)."""

    def start(
        self,
        instruction: str,
        demo_frames: torch.Tensor | np.ndarray | None = None,
        demo_episode: tuple[Path, int, str] | None = None,
        episode_length: int | None = None,
        seed: int | None = None,
    ) -> Any:
        """Start an episode with a demo and a noise seed; returns its session."""

    def predict(self, sessions: list[Any], images: Any, states: Any) -> np.ndarray:
        """``(B, H, A)`` chunks for ``B`` sessions' ``(B, V, 3, H, W)`` images and ``(B, S)`` states."""


@dataclass(frozen=True)
class Demo:
    """A demonstration as the policy takes it at reset."""

    frames: torch.Tensor | None  # (T, 3, h, w) uint8 (None: the method reads no demo)
    source: tuple[Path, int, str] | None  # (dataset root, episode, camera) for the demo-feature cache
    episode_length: int | None  # expected robot episode length (whole-demo methods), else None


@dataclass(frozen=True)
class ProbeState:
    """One held-out state with its own demo and another episode's."""

    episode: int  # robot episode
    frame: int  # its step t
    instruction: str
    images: np.ndarray  # (V, 3, H, W) uint8, the training camera order
    state: np.ndarray  # (S,) raw state
    demo: Demo  # the episode's paired demo
    swap: Demo  # another episode's demo
    swap_episode: int  # the robot episode whose demo ``swap`` is
    same_instruction: bool  # whether that episode has the same instruction


@dataclass(frozen=True)
class DemoUse:
    """The probe's result for one run."""

    run: str  # run name
    method: str  # method.type
    step: int  # checkpoint step
    states: int  # probe states N
    same_instruction_swaps: int  # swaps within the same instruction (the rest: another instruction)
    noise_change: float  # mean ||a_right - a_noise||
    demo_change: float  # mean ||a_right - a_swap|| (swapped demo and the other seed)
    same_noise_demo_change: float  # mean ||a_right - a_swap_seed0||
    ratio: float  # demo_change / noise_change (~1: the demo is ignored)
    same_noise_ratio: float  # same_noise_demo_change / noise_change (0: the demo is ignored)
    closed_loop: dict[str, Any] | None = None  # success with the right vs swapped demos (closed_loop_use)

    def to_json(self) -> dict[str, Any]:
        """JSON-serializable fields."""
        return asdict(self)


def _chunk_norm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(N,)`` L2 distance of ``(N, H, A)`` chunks."""
    return np.linalg.norm((a - b).reshape(len(a), -1), axis=1)


def action_changes(policy: ChunkPolicy, probes: list[ProbeState]) -> dict[str, float]:
    """Mean action changes caused by the noise seed, by swapping the demo, and by both.

    Returns:
        ``noise_change``, ``demo_change`` and ``same_noise_demo_change`` (see the module docstring).
    """
    if not probes:
        raise InvalidInputError("the demo-use probe needs at least one state")

    def plan(demo_of: str, seed: int) -> np.ndarray:
        sessions = []
        for p in probes:
            demo = p.demo if demo_of == "right" else p.swap
            sessions.append(
                policy.start(
                    p.instruction, demo.frames, demo.source, episode_length=demo.episode_length, seed=seed
                )
            )
        images = np.stack([p.images for p in probes])
        states = np.stack([p.state for p in probes])
        return np.asarray(policy.predict(sessions, images, states), dtype=np.float64)

    right, noise = plan("right", 0), plan("right", 1)
    swap, swap_same_noise = plan("swap", 1), plan("swap", 0)
    return {
        "noise_change": float(_chunk_norm(right, noise).mean()),
        "demo_change": float(_chunk_norm(right, swap).mean()),
        "same_noise_demo_change": float(_chunk_norm(right, swap_same_noise).mean()),
    }


def choose_swaps(episodes: list[int], instructions: dict[int, str], seed: int) -> dict[int, int]:
    """For each episode another one whose demo replaces its own: of the same instruction where possible.

    Args:
        episodes: The probe episodes (at least two).
        instructions: Instruction of each episode.
        seed: Seed of the choice.

    Returns:
        ``{episode: other episode}`` (never the episode itself).
    """
    if len(episodes) < 2:
        raise InvalidInputError(
            "the demo-use probe needs at least two episodes (one's demo replaces the other's)"
        )
    rng = np.random.default_rng(seed)
    swaps = {}
    for e in episodes:
        same = [o for o in episodes if o != e and instructions[o] == instructions[e]]
        pool = same or [o for o in episodes if o != e]
        swaps[e] = int(pool[int(rng.integers(len(pool)))])
    return swaps


def probe_states(run_dir: Path, policy: Any, episodes: int, seed: int = 0) -> list[ProbeState]:
    """``episodes`` held-out states of a run's dataset, one frame per episode, with their demos.

    Args:
        run_dir: The run directory (its ``config.yaml`` names the datasets).
        policy: The run's :class:`~framework.inference.BatchedPolicy` (its method, cameras and keys).
        episodes: How many episodes to probe (spread evenly over the held-out ones).
        seed: Seed of the frames and swaps.
    """
    from framework.config.loader import load_experiment
    from framework.data.demo_cameras import dataset_episode_names
    from framework.data.demos import DemoProcessor
    from framework.data.samples import pair_episodes
    from framework.rundir.layout import CONFIG_FILE
    from framework.training.data import open_datasets

    (run,) = load_experiment(Path(run_dir) / CONFIG_FILE)
    data = run.config.data
    robot, demo_dataset = open_datasets(data)
    trained = set(range(robot.num_episodes)) if data.episodes is None else set(data.episodes)
    held_out = [e for e in range(robot.num_episodes) if e not in trained] or sorted(trained)
    picks = sorted(
        {held_out[int(i)] for i in np.linspace(0, len(held_out) - 1, min(episodes, len(held_out)))}
    )
    processor = DemoProcessor.for_method(policy.policy.method.data_requirements(), data.demo_cameras)
    pairs = pair_episodes(robot, demo_dataset, picks) if processor.needs_demo else {}
    names = dataset_episode_names(robot) if data.demo_cameras else None
    rng = np.random.default_rng(seed)
    cameras = list(policy.meta["cameras"])
    state_key = policy.meta["state_key"]

    def demo_of(episode: int) -> Demo:
        if not processor.needs_demo:
            return Demo(None, None, None)
        dataset, demo_episode = pairs[episode]
        camera = processor.camera_of(dataset, names=names[episode] if names is not None else ())
        frames = processor.from_dataset(dataset, demo_episode, camera)
        if processor.mode == "uniform":
            return Demo(frames, (Path(dataset.root), demo_episode, camera), None)
        return Demo(frames, None, robot.episode(episode).length)

    columns = {e: robot.read_columns(e, ["task_index", state_key]) for e in picks}
    instructions = {e: robot.tasks[int(columns[e]["task_index"][0])] for e in picks}
    swaps = choose_swaps(picks, instructions, seed)
    demos = {e: demo_of(e) for e in picks}  # each demo decoded once: it is one episode's and another's swap
    probes = []
    for e in picks:
        t = int(rng.integers(robot.episode(e).length))
        images = np.concatenate([robot.read_frames(c, e, [t]) for c in cameras]).transpose(0, 3, 1, 2)
        state = columns[e][state_key][t].astype(np.float32)
        probes.append(
            ProbeState(
                episode=e,
                frame=t,
                instruction=instructions[e],
                images=np.ascontiguousarray(images),
                state=state,
                demo=demos[e],
                swap=demos[swaps[e]],
                swap_episode=swaps[e],
                same_instruction=instructions[swaps[e]] == instructions[e],
            )
        )
    return probes


def demo_use(run_dir: Path, episodes: int = 16, device: str = "cpu", seed: int = 0) -> DemoUse:
    """The demo-use probe of a run directory's latest checkpoint (or of a checkpoint directory).

    Raises:
        InvalidInputError: No checkpoint or config there; fewer than two probe episodes.
    """
    from framework.inference import BatchedPolicy

    policy = BatchedPolicy.from_run(Path(run_dir), device=device, seed=seed)
    run_dir = Path(policy.meta["checkpoint"]).parent.parent
    probes = probe_states(run_dir, policy, episodes, seed)
    changes = action_changes(policy, probes)
    noise = changes["noise_change"]
    return DemoUse(
        run=str(policy.meta["run_name"]),
        method=policy.policy.method.config.type,
        step=int(policy.meta["step"]),
        states=len(probes),
        same_instruction_swaps=sum(p.same_instruction for p in probes),
        noise_change=noise,
        demo_change=changes["demo_change"],
        same_noise_demo_change=changes["same_noise_demo_change"],
        ratio=changes["demo_change"] / noise if noise > 0 else float("inf"),
        same_noise_ratio=changes["same_noise_demo_change"] / noise if noise > 0 else float("inf"),
        closed_loop=closed_loop_use(run_dir),
    )


def closed_loop_use(run_dir: Path) -> dict[str, Any] | None:
    """Success with the right demos (``eval``) against swapped ones (``eval_swapped_demos``), if both exist.

    Returns:
        ``{"right": {"successes", "episodes", "rate", "interval"}, "swapped": {...}, "difference"}`` (rates
        as fractions, 95% Wilson intervals), pooled over the episodes both evaluations share; None when
        either evaluation is missing.
    """
    from framework.evaluation import records as rec
    from framework.evaluation.stats import wilson_interval

    right_dir, swapped_dir = rec.eval_dir_of(run_dir), rec.eval_dir_of(run_dir, swapped_demos=True)
    right = {(r["task"], r["seed_index"]): r for r in rec.read_records(right_dir / rec.EPISODES)}
    swapped = {(r["task"], r["seed_index"]): r for r in rec.read_records(swapped_dir / rec.EPISODES)}
    shared = sorted(set(right) & set(swapped))
    if not shared:
        return None

    def pooled(records: dict) -> dict[str, Any]:
        k = sum(bool(records[key]["success"]) for key in shared)
        return {
            "successes": k,
            "episodes": len(shared),
            "rate": k / len(shared),
            "interval": wilson_interval(k, len(shared)),
        }

    out = {"right": pooled(right), "swapped": pooled(swapped)}
    out["difference"] = out["right"]["rate"] - out["swapped"]["rate"]
    return out


def format_demo_use(results: list[DemoUse]) -> str:
    """A readable table of probe results, one line per run."""
    lines = [
        "run | method | step | states (same-instruction swaps) | noise change | demo-use ratio | same-noise"
    ]
    for r in results:
        lines.append(
            f"{r.run} | {r.method} | {r.step} | {r.states} ({r.same_instruction_swaps}) | "
            f"{r.noise_change:.4f} | {r.ratio:.2f} | {r.same_noise_ratio:.2f}"
        )
    for r in results:
        loop = r.closed_loop
        if loop is None:
            lines.append(f"{r.run}: closed loop: no eval and eval_swapped_demos to compare")
            continue
        cells = []
        for name in ("right", "swapped"):
            e = loop[name]
            low, high = e["interval"]
            cells.append(
                f"{name} demos {100 * e['rate']:.1f}% [{100 * low:.1f}, {100 * high:.1f}] n={e['episodes']}"
            )
        lines.append(
            f"{r.run}: closed loop: {'; '.join(cells)}; difference {100 * loop['difference']:+.1f} points"
        )
    return "\n".join(lines) + "\n"


def dumps(results: list[DemoUse]) -> str:
    """JSON of the results (a list, one object per run)."""
    return json.dumps([r.to_json() for r in results], indent=2)


def _labels(results: Sequence[DemoUse]) -> list[str]:
    """Method names where they tell the runs apart, else run names."""
    methods = [r.method for r in results]
    return methods if len(set(methods)) == len(methods) else [r.run for r in results]


def demo_use_figure(results: Sequence[DemoUse]) -> Figure | None:
    """The probe's results as a figure (None when there are none).

    Left panel: each run's demo-use ratio and same-noise ratio (bars, value above; a non-finite ratio is
    left out), with the ratio of a policy that ignores its demo (1) dashed. Right panel, when some run has
    both evaluations (:attr:`DemoUse.closed_loop`): its success with the right and with the swapped demos
    in percent, with 95% Wilson error bars.
    """
    from matplotlib.figure import Figure

    if not results:
        return None
    labels = _labels(results)
    looped = [(label, r.closed_loop) for label, r in zip(labels, results, strict=True) if r.closed_loop]
    figure = Figure(figsize=(4.0 + 0.9 * len(results) + (3.0 + 0.9 * len(looped) if looped else 0), 3.8))
    axes = figure.subplots(1, 2 if looped else 1, squeeze=False)[0]
    xs = np.arange(len(results))
    ax = axes[0]
    for offset, name, values in (
        (-0.2, "demo-use ratio (swap + new noise)", [r.ratio for r in results]),
        (0.2, "same-noise ratio (swap only)", [r.same_noise_ratio for r in results]),
    ):
        heights = [v if math.isfinite(v) else np.nan for v in values]
        bars = ax.bar(xs + offset, heights, 0.4, label=name, edgecolor="black", linewidth=0.3)
        ax.bar_label(bars, fmt="%.2f", fontsize=7)
    ax.axhline(1.0, color="gray", linestyle="--", linewidth=0.9, label="demo ignored (ratio 1)")
    ax.set_xticks(xs, labels, rotation=20, ha="right")
    ax.set_ylabel("action change / noise-seed change")
    ax.set_title("open loop: demo swap vs noise seed", fontsize=9)
    finite = [v for r in results for v in (r.ratio, r.same_noise_ratio) if math.isfinite(v)]
    ax.set_ylim(0, 1.35 * max([1.0, *finite]))  # headroom: the legend sits above the tallest bar's label
    ax.legend(fontsize=7, loc="upper left", ncols=3)
    if looped:
        ax = axes[1]
        at = np.arange(len(looped))
        for offset, name in ((-0.2, "right"), (0.2, "swapped")):
            pools = [loop[name] for _, loop in looped]
            rates = [100 * p["rate"] for p in pools]
            errors = (
                [max(0.0, r - 100 * p["interval"][0]) for r, p in zip(rates, pools, strict=True)],
                [max(0.0, 100 * p["interval"][1] - r) for r, p in zip(rates, pools, strict=True)],
            )
            ax.bar(
                at + offset,
                rates,
                0.4,
                yerr=errors,
                capsize=3,
                label=f"{name} demos",
                edgecolor="black",
                linewidth=0.3,
                error_kw={"elinewidth": 0.8},
            )
        ax.set_xticks(at, [label for label, _ in looped], rotation=20, ha="right")
        ax.set_ylim(0, 105)
        ax.set_ylabel("success rate (%)")
        ax.set_title("closed loop: right vs swapped demo (95% Wilson)", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    figure.set_layout_engine("constrained")
    return figure


def plot_demo_use(results: Sequence[DemoUse], path: Path) -> Path | None:
    """:func:`demo_use_figure` as a PNG at ``path`` (atomic); None when there is nothing to plot."""
    from framework.results.plots import save_png

    figure = demo_use_figure(results)
    return None if figure is None else save_png(figure, Path(path))
