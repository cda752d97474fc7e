"""Do a method's demo features tell a family's targets apart? A linear probe on them.

Where one instruction covers several targets (the tabletop's demo-needed families: "Press the button the
demonstration presses" for the pink and the blue button), only the demo says which. Before asking why a
policy does not follow its demo, ask whether the features it reads could: fit a linear classifier of the
target on the demo representations of the training episodes and test it on the evaluation seeds' demos
(other initial layouts, the same demonstrator).

Three representations per demo, the last two as the trained policy computes them:

* ``pixels``: 16 of the demo frames the method reads, spaced uniformly, each average-pooled to 16 x 16
  (the reference: what a linear read-out of the video itself gets);
* ``encoder``: the frozen encoder's output (the cached demo features: V-JEPA 2 / SigLIP tokens, or UniSkill's
  ISD skill table averaged over the demo), flattened;
* ``tokens``: what the VLM reads, the trained resampler's video tokens (UniSkill: its projected skill token
  averaged over the demo), flattened;
* UniSkill only, ``token@0%``, ``token@25%``, ``token@50%``, ``token@75%``: the one projected skill token
  the policy reads at a single step, the skill-table row at that fraction of the demo. A policy reads
  one row per step, not the average, so a pooled ``tokens`` score can overstate what a step sees.

Two questions per family:

* ``which``: the target's name (pink or blue button). The demos are recorded in the episode's own layout
  and the candidates' positions are drawn per episode, so the name is a relation (the hand ends at the
  object of that colour), not a linear function of the frames: a low score does not say the demo is
  unreadable.
* ``where``: the position the demo acts on, which is what a policy has to copy: ridge regression of the
  acted object's initial (x, y) (the benchmark's :meth:`~framework.core.benchmark.Benchmark.acted_object`
  in the episode's ``initial_state``), scored as the share of demos whose predicted point lies nearer
  the right candidate than the others. Benchmarks that do not name acted objects get ``which`` only.

The read-out is ridge regression with an unpenalized intercept (features scaled by their standard
deviation over the training demos; the ridge strength picked by the closed-form leave-one-out score on
them), solved in its dual form, so that a demo's thousands of features cost nothing with a hundred
training demos. Chance is ``1 / targets`` for both questions. A high ``where`` score on ``pixels`` and
chance on ``encoder`` says the encoder loses what the demo shows; a high score on ``tokens`` with a
demo-use ratio near 1 says the policy has the information and does not act on it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from framework.core.errors import InvalidInputError

LEVELS = ("pixels", "encoder", "tokens")  # the representations every demo method has (module docstring)
STEP_FRACTIONS = (0.0, 0.25, 0.5, 0.75)  # UniSkill's per-step tokens: demo positions probed (docstring)
QUESTIONS = ("which", "where")  # what is read out of them (module docstring)
PIXEL_GRID = 16  # the pixels representation: each frame average-pooled to PIXEL_GRID x PIXEL_GRID,
PIXEL_FRAMES = 16  # of this many frames spaced uniformly over the demo (any demo length: one width)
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
    """Fit a ridge classifier of the labels on ``train_x`` and score it on ``test_x`` (``which``).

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
    labels = sorted(set(train_y))
    if len(train_x) < 3 or len(labels) < 2:
        raise InvalidInputError(
            f"the linear probe needs >= 3 training demos of >= 2 targets, got {len(train_x)} of {labels}"
        )
    unseen = sorted(set(test_y) - set(labels))
    if unseen:
        raise InvalidInputError(f"test targets {unseen} have no training demo (training targets: {labels})")
    truth = np.array([labels.index(y) for y in train_y])
    targets = np.eye(len(labels))[truth]  # (N, K) one-hot
    test_truth = np.array([labels.index(y) for y in test_y])

    def right_label(rows: str, predicted: np.ndarray) -> np.ndarray:
        return predicted.argmax(axis=1) == (truth if rows == "train" else test_truth)

    return _fit_and_score(train_x, targets, test_x, right_label)


def ridge_where_probe(
    train_x: np.ndarray,
    train_candidates: np.ndarray,
    train_truth: np.ndarray,
    test_x: np.ndarray,
    test_candidates: np.ndarray,
    test_truth: np.ndarray,
) -> RidgeFit:
    """Regress the acted-on position on the features and score the nearest candidate (``where``).

    Args:
        train_x: ``(N, F)`` training features (N >= 3).
        train_candidates: ``(N, C, 2)`` each training demo's candidate positions (C >= 2).
        train_truth: ``(N,)`` index of the candidate each training demo acts on.
        test_x: ``(M, F)`` test features.
        test_candidates: ``(M, C, 2)``.
        test_truth: ``(M,)``.

    Returns:
        The share of test demos whose predicted position is nearest the right candidate, its interval and
        the same share under leave-one-out on the training demos.

    Raises:
        InvalidInputError: Fewer than 3 training rows or 2 candidates, mismatched shapes.
    """
    if len(train_x) < 3 or train_candidates.ndim != 3 or train_candidates.shape[1] < 2:
        raise InvalidInputError(
            f"the where probe needs >= 3 training demos with >= 2 candidates each, got candidates of shape "
            f"{train_candidates.shape}"
        )
    if train_candidates.shape[1:] != test_candidates.shape[1:] or len(train_x) != len(train_candidates):
        raise InvalidInputError(
            f"candidate shapes differ: train {train_candidates.shape} for {len(train_x)} demos, test "
            f"{test_candidates.shape}"
        )
    acted = train_candidates[np.arange(len(train_truth)), train_truth]  # (N, 2) what is regressed

    def nearest_right(rows: str, predicted: np.ndarray) -> np.ndarray:
        candidates, truth = (
            (train_candidates, train_truth) if rows == "train" else (test_candidates, test_truth)
        )
        distances = np.linalg.norm(candidates - predicted[:, None, :], axis=-1)  # (N, C)
        return distances.argmin(axis=1) == truth

    return _fit_and_score(train_x, acted, test_x, nearest_right)


def _fit_and_score(
    train_x: np.ndarray,
    targets: np.ndarray,
    test_x: np.ndarray,
    right: Callable[[str, np.ndarray], np.ndarray],
) -> RidgeFit:
    """Dual ridge of ``targets`` ``(N, K)`` on ``train_x``, strength by leave-one-out, scored by ``right``.

    ``right(rows, predicted)`` with ``rows`` ``"train"`` (leave-one-out predictions ``(N, K)``) or
    ``"test"`` (``(M, K)``) says which rows are right, as a boolean array.
    """
    from framework.evaluation.stats import wilson_interval

    if train_x.shape[1] != test_x.shape[1]:
        raise InvalidInputError(f"feature widths differ: train {train_x.shape[1]}, test {test_x.shape[1]}")
    mean = train_x.mean(axis=0)
    std = train_x.std(axis=0)
    std[std < 1e-8] = 1.0  # constant features carry nothing: left at 0 after centering
    a = (train_x - mean) / std
    b = (test_x - mean) / std
    y_mean = targets.mean(axis=0)
    kernel = a @ a.T  # (N, N)
    scale = float(np.mean(np.diag(kernel))) or 1.0
    best: tuple[float, float, np.ndarray] | None = None  # (loo score, strength, dual coefficients)
    for strength in RIDGE_GRID:
        inverse = np.linalg.inv(kernel + strength * scale * np.eye(len(a)))
        alpha = inverse @ (targets - y_mean)  # (N, K)
        # the hat matrix of the fit with its unpenalized intercept: 1/N + K (K + lambda I)^-1 (K centered)
        hat = kernel @ inverse
        fitted = y_mean + hat @ (targets - y_mean)
        leverage = 1.0 / len(a) + np.diag(hat)
        loo = targets - (targets - fitted) / (1.0 - leverage)[:, None]  # closed-form LOO predictions
        score = float(np.mean(right("train", loo)))
        if best is None or score > best[0]:
            best = (score, strength, alpha)
    assert best is not None
    loo_accuracy, strength, alpha = best
    hits = right("test", y_mean + b @ a.T @ alpha)
    correct, tests = int(np.sum(hits)), len(hits)
    return RidgeFit(
        accuracy=correct / tests if tests else float("nan"),
        correct=correct,
        tests=tests,
        interval=wilson_interval(correct, tests) if tests else (float("nan"), float("nan")),
        loo_accuracy=loo_accuracy,
        strength=strength,
    )


@torch.no_grad()
def demo_representations(method: Any, frames: torch.Tensor) -> dict[str, np.ndarray]:
    """The ``pixels``, ``encoder`` and ``tokens`` representations of demos (module docstring).

    Args:
        method: A built method with a demo-video-tokens component (``demo_tokens``) or UniSkill's
            ``skill_table`` / ``proj`` / ``norm``.
        frames: ``(B, T, 3, H, W)`` uint8 demo frames as the method's demo processor gives them.

    Returns:
        ``{"pixels": (B, 16 * 3 * 16 * 16), "encoder": (B, F_enc), "tokens": (B, F_tok)}`` float64; for a
        skill table also ``"token@P%"`` ``(B, D)``, the projected token of row ``round(P / 100 * (L - 1))``
        for each fraction of ``STEP_FRACTIONS``.

    Raises:
        InvalidInputError: The method has neither component.
    """
    from backbones.video.tokens import DemoVideoTokens

    b, t = frames.shape[:2]
    uniform = torch.linspace(0, t - 1, PIXEL_FRAMES).round().long()  # the same width for any demo length
    picked = frames[:, uniform].flatten(0, 1).float() / 255.0
    pixels = _flat(torch.nn.functional.adaptive_avg_pool2d(picked, PIXEL_GRID).reshape(b, PIXEL_FRAMES, -1))
    component = getattr(method, "demo_tokens", None)
    if isinstance(component, DemoVideoTokens):
        features = component.video_features(None, frames)
        tokens = component(features)
        return {"pixels": pixels, "encoder": _flat(features), "tokens": _flat(tokens)}
    if hasattr(method, "skill_table"):
        skills = method.skill_table(frames)  # (B, L, 64)
        tokens = method.norm(method.proj(skills))  # (B, L, D): the one video token at each demo index
        reps = {"pixels": pixels, "encoder": _flat(skills.mean(dim=1)), "tokens": _flat(tokens.mean(dim=1))}
        last = tokens.shape[1] - 1
        for fraction in STEP_FRACTIONS:
            reps[step_level(fraction)] = _flat(tokens[:, round(fraction * last)])
        return reps
    raise InvalidInputError(
        f"method {method.config.type!r}: no demo representation to probe (it has neither a demo_tokens "
        "component nor a skill table)"
    )


def step_level(fraction: float) -> str:
    """The name of the per-step token representation at ``fraction`` of the demo, e.g. ``token@25%``."""
    return f"token@{round(100 * fraction)}%"


def _flat(x: torch.Tensor) -> np.ndarray:
    return x.float().flatten(1).cpu().numpy().astype(np.float64)


@dataclass(frozen=True)
class FamilyProbe:
    """The probe of one family (an instruction with several targets)."""

    instruction: str
    targets: list[str]  # the family's target tasks
    chance: float  # 1 / len(targets)
    train_demos: int
    fits: dict[str, dict[str, RidgeFit]]  # per question (QUESTIONS: "where" when known), per representation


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


def _recorded_episodes(dataset: Any) -> list[dict[str, Any]]:
    """Each episode's entry of a benchmark dataset's ``meta/benchmark.json`` (its task name at least)."""
    from framework.data.demo_cameras import BENCHMARK_FILE

    path = Path(dataset.root) / "meta" / BENCHMARK_FILE
    recorded = dataset.read_meta_json(BENCHMARK_FILE)
    if recorded is None:
        raise InvalidInputError(
            f"{path}: missing; the demo-feature probe needs each episode's task name (the tabletop "
            "benchmark writes it as episodes[i].task)"
        )
    try:
        episodes = list(recorded["episodes"])
        for e in episodes:
            str(e["task"])
    except (KeyError, TypeError) as err:
        expected = "{'episodes': [{'task': NAME, ...}, ...]}"
        raise InvalidInputError(f"{path}: expected {expected} ({err})") from None
    return episodes


def _candidates(
    acted: dict[str, str], targets: Sequence[str], initial_states: Sequence[Any], where: str
) -> np.ndarray:
    """``(N, C, 2)`` each episode's candidate (x, y): the acted object of each target task, in order.

    Raises:
        InvalidInputError: An initial state without one of them (``where`` names the files).
    """
    out = []
    for state in initial_states:
        try:
            out.append([[float(v) for v in state[acted[t]][:2]] for t in targets])
        except (KeyError, TypeError, IndexError, ValueError):
            names = [acted[t] for t in targets]
            raise InvalidInputError(
                f"{where}: an episode's initial_state lacks the (x, y, ...) position of {names}"
            ) from None
    return np.asarray(out, dtype=np.float64)


def _encode(method: Any, demos: list[torch.Tensor], batch: int = 8) -> dict[str, np.ndarray]:
    """Representations of demos of possibly different lengths (UniSkill's whole demos): by length groups."""
    by_shape: dict[tuple[int, ...], list[int]] = {}
    for i, d in enumerate(demos):
        by_shape.setdefault(tuple(d.shape), []).append(i)
    rows: dict[str, dict[int, np.ndarray]] = {}
    for indices in by_shape.values():
        for lo in range(0, len(indices), batch):
            chunk = indices[lo : lo + batch]
            reps = demo_representations(method, torch.stack([demos[i] for i in chunk]))
            for level, rep in reps.items():
                rows.setdefault(level, {}).update(zip(chunk, rep, strict=True))
    return {level: np.stack([by_demo[i] for i in range(len(demos))]) for level, by_demo in rows.items()}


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
    recorded = _recorded_episodes(robot)
    tasks = [str(e["task"]) for e in recorded]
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
    acted = {t: bench.acted_object(t) for t in wanted}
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
        train_labels, test_labels = [tasks[e] for e in train_eps], [ep.task for ep in test_eps]
        levels = list(train)  # LEVELS, then a skill table's per-step tokens
        fits = {"which": {lv: ridge_probe(train[lv], train_labels, test[lv], test_labels) for lv in levels}}
        if all(acted[t] is not None for t in targets):
            where = f"{Path(robot.root) / 'meta'} and {bench.root}"
            train_cand = _candidates(
                acted, targets, [recorded[e].get("initial_state") for e in train_eps], where
            )
            test_cand = _candidates(acted, targets, [ep.initial_state for ep in test_eps], where)
            train_truth = np.array([targets.index(y) for y in train_labels])
            test_truth = np.array([targets.index(y) for y in test_labels])
            fits["where"] = {
                lv: ridge_where_probe(train[lv], train_cand, train_truth, test[lv], test_cand, test_truth)
                for lv in levels
            }
        results.append(FamilyProbe(instruction, targets, 1.0 / len(targets), len(train_eps), fits))
    return DemoFeatureProbe(
        run=str(policy.meta["run_name"]),
        method=method.config.type,
        step=int(policy.meta["step"]),
        families=results,
    )


def format_demo_features(results: list[DemoFeatureProbe]) -> str:
    """A readable table: one line per run, family, question and representation."""
    lines = [
        "run | method | step | family (targets) | question | representation | test accuracy [95%] | "
        "LOO train | chance"
    ]
    for r in results:
        for f in r.families:
            for question, by_level in f.fits.items():
                for level, fit in by_level.items():
                    low, high = fit.interval
                    accuracy = f"{100 * fit.accuracy:.1f}% [{100 * low:.1f}, {100 * high:.1f}] n={fit.tests}"
                    lines.append(
                        f"{r.run} | {r.method} | {r.step} | {f.instruction} ({', '.join(f.targets)}) | "
                        f"{question} | {level} | {accuracy} | {100 * fit.loo_accuracy:.1f}% "
                        f"n={f.train_demos} | {100 * f.chance:.0f}%"
                    )
    return "\n".join(lines) + "\n"
