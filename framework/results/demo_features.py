"""Do a method's demo features tell a family's targets apart? A linear probe on them.

Where one instruction covers several targets (the tabletop's demo-needed families: "Press the button the
demonstration presses" for the pink and the blue button), only the demo says which. Before asking why a
policy does not follow its demo, ask whether the features it reads could: fit a linear classifier of the
target on the demo representations of the training episodes and test it on the evaluation seeds' demos
(other initial layouts, the same demonstrator).

Two representations per demo, both as the trained policy computes them:

* ``encoder``: the frozen encoder's output (the cached demo features: V-JEPA 2 / SigLIP tokens, or UniSkill's
  ISD skill table averaged over the demo), flattened;
* ``tokens``: what the VLM reads, the trained resampler's video tokens (UniSkill: its projected skill token
  averaged over the demo), flattened.

The classifier is ridge regression on one-hot targets with an unpenalized intercept (features scaled by
their standard deviation over the training demos; the ridge strength picked by the closed-form
leave-one-out error on them), solved in its dual form, so that a demo's thousands of features cost nothing
with a hundred training demos. Accuracy at chance (``1 / targets``) on
the evaluation demos means the representation does not carry the target; high accuracy means it does, and
a policy that still ignores the demo fails to read it (training length, resampler, the action expert).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from framework.core.errors import InvalidInputError

LEVELS = ("encoder", "tokens")  # the representations probed (module docstring)
RIDGE_GRID = tuple(10.0**p for p in range(-3, 6))  # ridge strengths tried, relative to mean(diag K)


@dataclass(frozen=True)
class RidgeFit:
    """A probe's result on one family and one representation."""

    accuracy: float  # on the test demos
    correct: int  # test demos classified right
    tests: int  # test demos
    interval: tuple[float, float]  # 95% Wilson interval of the accuracy
    loo_accuracy: float  # leave-one-out accuracy on the training demos at the chosen strength
    strength: float  # the chosen ridge strength (relative to the mean squared feature norm)


def ridge_probe(
    train_x: np.ndarray, train_y: Sequence[str], test_x: np.ndarray, test_y: Sequence[str]
) -> RidgeFit:
    """Fit a ridge classifier of the labels on ``train_x`` and score it on ``test_x``.

    Args:
        train_x: ``(N, F)`` training features (N >= 3).
        train_y: ``N`` labels, at least two distinct ones.
        test_x: ``(M, F)`` test features.
        test_y: ``M`` labels (each one of ``train_y``'s).

    Returns:
        The test accuracy, its interval and the leave-one-out accuracy on the training set.

    Raises:
        InvalidInputError: Fewer than 3 training rows or 2 labels, a test label unseen in training,
            mismatched widths.
    """
    from framework.evaluation.stats import wilson_interval

    labels = sorted(set(train_y))
    if len(train_x) < 3 or len(labels) < 2:
        raise InvalidInputError(
            f"the linear probe needs >= 3 training demos of >= 2 targets, got {len(train_x)} of {labels}"
        )
    unseen = sorted(set(test_y) - set(labels))
    if unseen:
        raise InvalidInputError(f"test targets {unseen} have no training demo (training targets: {labels})")
    if train_x.shape[1] != test_x.shape[1]:
        raise InvalidInputError(f"feature widths differ: train {train_x.shape[1]}, test {test_x.shape[1]}")
    mean = train_x.mean(axis=0)
    std = train_x.std(axis=0)
    std[std < 1e-8] = 1.0  # constant features carry nothing: left at 0 after centering
    a = (train_x - mean) / std
    b = (test_x - mean) / std
    targets = np.eye(len(labels))[[labels.index(y) for y in train_y]]  # (N, K) one-hot
    y_mean = targets.mean(axis=0)
    kernel = a @ a.T  # (N, N)
    scale = float(np.mean(np.diag(kernel))) or 1.0
    truth = np.array([labels.index(y) for y in train_y])
    best: tuple[float, float, np.ndarray] | None = None  # (loo accuracy, strength, dual coefficients)
    for strength in RIDGE_GRID:
        inverse = np.linalg.inv(kernel + strength * scale * np.eye(len(a)))
        alpha = inverse @ (targets - y_mean)  # (N, K)
        # the hat matrix of the fit with its unpenalized intercept: 1/N + K (K + lambda I)^-1 (K centered)
        hat = kernel @ inverse
        fitted = y_mean + hat @ (targets - y_mean)
        leverage = 1.0 / len(a) + np.diag(hat)
        loo = (targets - (targets - fitted) / (1.0 - leverage)[:, None]).argmax(axis=1)  # closed-form LOO
        accuracy = float(np.mean(loo == truth))
        if best is None or accuracy > best[0]:
            best = (accuracy, strength, alpha)
    assert best is not None
    loo_accuracy, strength, alpha = best
    predicted = (y_mean + b @ a.T @ alpha).argmax(axis=1)
    correct = int(sum(labels[int(p)] == y for p, y in zip(predicted, test_y, strict=True)))
    return RidgeFit(
        accuracy=correct / len(test_y) if len(test_y) else float("nan"),
        correct=correct,
        tests=len(test_y),
        interval=wilson_interval(correct, len(test_y)) if len(test_y) else (float("nan"), float("nan")),
        loo_accuracy=loo_accuracy,
        strength=strength,
    )


@torch.no_grad()
def demo_representations(method: Any, frames: torch.Tensor) -> dict[str, np.ndarray]:
    """The ``encoder`` and ``tokens`` representations of demos (module docstring).

    Args:
        method: A built method with a demo-video-tokens component (``demo_tokens``) or UniSkill's
            ``skill_table`` / ``proj`` / ``norm``.
        frames: ``(B, T, 3, H, W)`` uint8 demo frames as the method's demo processor gives them.

    Returns:
        ``{"encoder": (B, F_enc), "tokens": (B, F_tok)}`` float64.

    Raises:
        InvalidInputError: The method has neither component.
    """
    from backbones.video.tokens import DemoVideoTokens

    component = getattr(method, "demo_tokens", None)
    if isinstance(component, DemoVideoTokens):
        features = component.video_features(None, frames)
        tokens = component(features)
        return {"encoder": _flat(features), "tokens": _flat(tokens)}
    if hasattr(method, "skill_table"):
        skills = method.skill_table(frames)  # (B, L, 64)
        tokens = method.norm(method.proj(skills))  # (B, L, D): the one video token at each demo index
        return {"encoder": _flat(skills.mean(dim=1)), "tokens": _flat(tokens.mean(dim=1))}
    raise InvalidInputError(
        f"method {method.config.type!r}: no demo representation to probe (it has neither a demo_tokens "
        "component nor a skill table)"
    )


def _flat(x: torch.Tensor) -> np.ndarray:
    return x.float().flatten(1).cpu().numpy().astype(np.float64)


@dataclass(frozen=True)
class FamilyProbe:
    """The probe of one family (an instruction with several targets)."""

    instruction: str
    targets: list[str]  # the family's target tasks
    chance: float  # 1 / len(targets)
    train_demos: int
    fits: dict[str, RidgeFit]  # per representation (LEVELS)


@dataclass(frozen=True)
class DemoFeatureProbe:
    """The probe's result for one run."""

    run: str
    method: str
    step: int
    families: list[FamilyProbe]

    def to_json(self) -> dict[str, Any]:
        """JSON-serializable fields."""
        return asdict(self)


def _episode_tasks(dataset: Any) -> list[str]:
    """The task name of each episode of a benchmark dataset (its ``meta/benchmark.json``)."""
    from framework.data.demo_cameras import BENCHMARK_FILE

    path = Path(dataset.root) / "meta" / BENCHMARK_FILE
    recorded = dataset.read_meta_json(BENCHMARK_FILE)
    if recorded is None:
        raise InvalidInputError(
            f"{path}: missing; the demo-feature probe needs each episode's task name (the tabletop "
            "benchmark writes it as episodes[i].task)"
        )
    try:
        return [str(e["task"]) for e in recorded["episodes"]]
    except (KeyError, TypeError) as err:
        expected = "{'episodes': [{'task': NAME, ...}, ...]}"
        raise InvalidInputError(f"{path}: expected {expected} ({err})") from None


def _encode(method: Any, demos: list[torch.Tensor], batch: int = 8) -> dict[str, np.ndarray]:
    """Representations of demos of possibly different lengths (UniSkill's whole demos): by length groups."""
    by_shape: dict[tuple[int, ...], list[int]] = {}
    for i, d in enumerate(demos):
        by_shape.setdefault(tuple(d.shape), []).append(i)
    rows: dict[str, dict[int, np.ndarray]] = {level: {} for level in LEVELS}
    for indices in by_shape.values():
        for lo in range(0, len(indices), batch):
            chunk = indices[lo : lo + batch]
            reps = demo_representations(method, torch.stack([demos[i] for i in chunk]))
            for level in LEVELS:
                rows[level].update(zip(chunk, reps[level], strict=True))
    return {level: np.stack([rows[level][i] for i in range(len(demos))]) for level in LEVELS}


def probe_demo_features(run_dir: Path, device: str = "cpu") -> DemoFeatureProbe:
    """Fit and test the linear probe for every family of a run's benchmark (module docstring).

    Training demos: those paired with the run's training episodes; test demos: the benchmark's evaluation
    seeds' demos (the run's demo kind) of the same tasks.

    Raises:
        InvalidInputError: Not a run of a benchmark; a method without demo representations; no family (no
            instruction with two targets among the training episodes).
    """
    from framework.config.loader import load_experiment
    from framework.core.benchmark import benchmark_for
    from framework.data.demo_cameras import dataset_episode_names
    from framework.data.demos import DemoProcessor
    from framework.data.samples import pair_episodes
    from framework.evaluation.demos import DemoSource, episode_names
    from framework.inference import BatchedPolicy
    from framework.rundir.layout import CONFIG_FILE
    from framework.training.data import open_datasets

    policy = BatchedPolicy.from_run(Path(run_dir), device=device)
    run_dir = Path(policy.meta["checkpoint"]).parent.parent
    (run,) = load_experiment(run_dir / CONFIG_FILE)
    data = run.config.data
    if data.benchmark is None:
        raise InvalidInputError(f"{run_dir}: the demo-feature probe needs a benchmark run (data.benchmark)")
    method = policy.policy.method
    requirements = method.data_requirements()
    processor = DemoProcessor.for_method(requirements, data.demo_cameras)
    if not processor.needs_demo:
        raise InvalidInputError(f"{run_dir}: method {method.config.type!r} reads no demo: nothing to probe")
    robot, demo_dataset = open_datasets(data)
    tasks = _episode_tasks(robot)
    trained = list(range(robot.num_episodes)) if data.episodes is None else list(data.episodes)
    instructions = {e: robot.episodes[e].tasks[0] for e in trained}
    families: dict[str, list[str]] = {}
    for e in trained:
        families.setdefault(instructions[e], [])
        if tasks[e] not in families[instructions[e]]:
            families[instructions[e]].append(tasks[e])
    families = {i: sorted(t) for i, t in families.items() if len(t) > 1}
    if not families:
        raise InvalidInputError(
            f"{run_dir}: no instruction covers two targets among the trained episodes (train on a "
            "demo-needed split, e.g. data.benchmark.split: demo_needed)"
        )
    pairs = pair_episodes(robot, demo_dataset, trained)
    bench = benchmark_for(data.benchmark, data.dataset)
    demos_kind = data.benchmark.demos
    source = DemoSource(
        requirements, bench.eval_demo_root(demos_kind), bench.training_pairs(demos_kind), data.demo_cameras
    )
    names = dataset_episode_names(robot)  # each episode's data.demo_cameras keys, as in training
    wanted = {t for targets in families.values() for t in targets}
    evals = bench.eval_episodes(demos_kind, sorted(wanted), None, None, 0, 0, "all")
    results = []
    for instruction, targets in families.items():
        train_eps = [e for e in trained if instructions[e] == instruction]
        train_frames = []
        for e in train_eps:
            dataset, demo_episode = pairs[e]
            camera = processor.camera_of(dataset, names=names[e])
            train_frames.append(processor.from_dataset(dataset, demo_episode, camera))
        test_eps = [ep for ep in evals if ep.task in targets]
        test_frames = [source.demo(ep.demo_episode, episode_names(ep)).frames for ep in test_eps]
        train = _encode(method, [torch.as_tensor(f) for f in train_frames])
        test = _encode(method, [torch.as_tensor(f) for f in test_frames])
        fits = {
            level: ridge_probe(
                train[level], [tasks[e] for e in train_eps], test[level], [ep.task for ep in test_eps]
            )
            for level in LEVELS
        }
        results.append(FamilyProbe(instruction, targets, 1.0 / len(targets), len(train_eps), fits))
    return DemoFeatureProbe(
        run=str(policy.meta["run_name"]),
        method=method.config.type,
        step=int(policy.meta["step"]),
        families=results,
    )


def format_demo_features(results: list[DemoFeatureProbe]) -> str:
    """A readable table: one line per run, family and representation."""
    lines = [
        "run | method | step | family (targets) | representation | test accuracy [95%] | LOO train | chance"
    ]
    for r in results:
        for f in r.families:
            for level, fit in f.fits.items():
                low, high = fit.interval
                lines.append(
                    f"{r.run} | {r.method} | {r.step} | {f.instruction} ({', '.join(f.targets)}) | {level} | "
                    f"{100 * fit.accuracy:.1f}% [{100 * low:.1f}, {100 * high:.1f}] n={fit.tests} | "
                    f"{100 * fit.loo_accuracy:.1f}% n={f.train_demos} | {100 * f.chance:.0f}%"
                )
    return "\n".join(lines) + "\n"
