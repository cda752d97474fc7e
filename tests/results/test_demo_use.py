"""The demo-use probe: a toy policy that ignores its demo scores ~1, one that follows it scores >> 1."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from framework.core.errors import InvalidInputError
from framework.results.demo_use import Demo, ProbeState, action_changes, choose_swaps

H, A = 4, 3


@dataclass
class _Session:
    demo: torch.Tensor | None
    seed: int


class _ToyPolicy:
    """Actions = noise of the session's seed (unit scale) + ``follow`` x the demo's mean pixel."""

    def __init__(self, follow: float) -> None:
        self.follow = follow
        self.started: list[tuple[str, int | None]] = []

    def start(self, instruction, demo_frames=None, demo_episode=None, episode_length=None, seed=None):
        self.started.append((instruction, seed))
        return _Session(demo_frames, int(seed))

    def predict(self, sessions, images, states):
        out = []
        for session, state in zip(sessions, states, strict=True):
            noise = np.random.default_rng(session.seed).normal(size=(H, A))
            demo = 0.0 if session.demo is None else float(session.demo.float().mean())
            out.append(noise + self.follow * demo + state[:1])
        return np.stack(out)


def _probes(n: int = 6) -> list[ProbeState]:
    rng = np.random.default_rng(0)
    demos = [Demo(torch.full((2, 3, 4, 4), 40 * i, dtype=torch.uint8), None, None) for i in range(n)]
    return [
        ProbeState(
            episode=i,
            frame=0,
            instruction="do what the demonstration shows",
            images=np.zeros((1, 3, 8, 8), np.uint8),
            state=rng.normal(size=2).astype(np.float32),
            demo=demos[i],
            swap=demos[(i + 1) % n],
            swap_episode=(i + 1) % n,
            same_instruction=True,
        )
        for i in range(n)
    ]


def test_a_policy_that_ignores_its_demo_scores_one() -> None:
    changes = action_changes(_ToyPolicy(follow=0.0), _probes())
    assert changes["noise_change"] > 0
    # worked by hand: with the demo ignored, a_swap (seed 1) is a_noise exactly, a_swap_seed0 is a_right
    assert changes["demo_change"] == pytest.approx(changes["noise_change"])
    assert changes["same_noise_demo_change"] == 0.0


def test_a_policy_that_follows_its_demo_scores_far_above_one() -> None:
    policy = _ToyPolicy(follow=1.0)
    changes = action_changes(policy, _probes())
    assert changes["demo_change"] / changes["noise_change"] > 10
    # the same-noise change is the demo's alone: demo i is 40 i, its swap demo i + 1 (the last wraps to 0),
    # so |delta| per element is 40 five times and 200 once, over H x A elements
    assert changes["same_noise_demo_change"] == pytest.approx((5 * 40 + 200) / 6 * np.sqrt(H * A), rel=1e-6)
    assert {seed for _, seed in policy.started} == {0, 1}  # both noise seeds were used


def test_swaps_stay_within_the_instruction_and_never_pick_the_episode_itself() -> None:
    instructions = {0: "a", 1: "a", 2: "b", 3: "b", 4: "c"}
    swaps = choose_swaps(list(instructions), instructions, seed=0)
    assert swaps[0] == 1 and swaps[1] == 0 and swaps[2] == 3 and swaps[3] == 2
    assert swaps[4] in (0, 1, 2, 3)  # the only "c": another instruction
    with pytest.raises(InvalidInputError, match="at least two episodes"):
        choose_swaps([0], {0: "a"}, seed=0)
    with pytest.raises(InvalidInputError, match="at least one state"):
        action_changes(_ToyPolicy(0.0), [])


def test_the_command_probes_a_trained_run(tiny_datasets, tmp_path, capsys) -> None:
    from framework.cli import main
    from framework.config.loader import load_experiment
    from framework.core import METHODS
    from framework.training.loop import train
    from tests.helpers import write_experiment

    exp = write_experiment(tmp_path / "exp.yaml", tiny_datasets, steps=2, warmup_steps=0, checkpoint_every=2)
    method = {"type": "seetraceact", **METHODS.get("seetraceact").tiny_overrides}
    overrides = [f"method.{k}={v}" for k, v in method.items()] + [f"data.demo_cache_dir={tmp_path / 'c'}"]
    (run,) = load_experiment(exp, overrides)
    train(run, tmp_path / "sta", progress=False)
    (plain,) = load_experiment(exp)
    train(plain, tmp_path / "nd", progress=False)
    argv = ["analyze", "demo-use", str(tmp_path / "sta"), str(tmp_path / "nd"), "--episodes", "4", "--json"]
    assert main([*argv, "--out", str(tmp_path / "demo_use.png")]) == 0
    sta, nd = json.loads(capsys.readouterr().out)
    assert (tmp_path / "demo_use.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    assert (sta["method"], nd["method"]) == ("seetraceact", "no_demo")
    assert sta["states"] == nd["states"] == 4 and sta["step"] == 2
    assert sta["same_instruction_swaps"] == 4  # 2 tasks x 2 episodes: each swap keeps the instruction
    assert nd["ratio"] == pytest.approx(1.0) and nd["same_noise_ratio"] == 0.0  # no_demo reads no demo
    assert sta["same_noise_ratio"] > 0  # an untrained SeeTraceAct's actions already depend on the demo
    assert main(["analyze", "demo-use", str(tmp_path / "nd"), "--episodes", "1"]) == 2
    assert Path(tmp_path / "sta" / "config.yaml").is_file()


def _episode(task: str, seed_index: int, instruction: str, demo: int):
    from framework.core.benchmark import EvalEpisode

    return EvalEpisode(
        task, 100 + seed_index, seed_index, instruction, {}, demo, 50, seed_index, False, "seen"
    )


def test_swapped_demos_show_the_family_s_other_target_else_another_seed() -> None:
    from framework.evaluation.demos import swap_demos

    episodes = [
        _episode("which_button_pink", 0, "press the one shown", 0),
        _episode("which_button_pink", 1, "press the one shown", 1),
        _episode("which_button_blue", 0, "press the one shown", 2),
        _episode("pick_coke", 0, "grab the coke", 3),
        _episode("pick_coke", 1, "grab the coke", 4),
        _episode("close_laptop", 0, "close the laptop", 5),
    ]
    swapped = swap_demos(episodes, seed=0)
    assert [e.task for e in swapped] == [e.task for e in episodes]  # the episodes stay, their demos change
    assert [(e.seed, e.noise_seed) for e in swapped] == [(e.seed, e.noise_seed) for e in episodes]
    assert swapped[0].demo_episode == swapped[1].demo_episode == 2  # the blue button's demo
    assert swapped[2].demo_episode in (0, 1)  # a pink button's
    assert (swapped[3].demo_episode, swapped[4].demo_episode) == (4, 3)  # no family: the other seed's demo
    assert swapped[5].demo_episode == 5  # alone in its task: kept


def test_closed_loop_use_pools_the_episodes_both_evaluations_share(tmp_path) -> None:
    from framework.evaluation.records import EPISODES
    from framework.results.demo_use import closed_loop_use

    def write(folder: str, outcomes: dict[int, bool]) -> None:
        (tmp_path / folder).mkdir()
        common = {"task": "t", "demos": "cross", "steps": 10, "wall_s": 1.0}
        lines = [
            json.dumps({**common, "seed": 100 + i, "seed_index": i, "success": ok, "failure": None})
            for i, ok in outcomes.items()
        ]
        (tmp_path / folder / EPISODES).write_text("\n".join(lines) + "\n")

    assert closed_loop_use(tmp_path) is None
    write("eval", {0: True, 1: True, 2: True, 3: False, 4: True})
    write("eval_swapped_demos", {0: True, 1: False, 2: False, 3: False})  # episode 4 not run yet
    loop = closed_loop_use(tmp_path)
    assert loop["right"]["successes"] == 3 and loop["right"]["episodes"] == 4
    assert loop["swapped"]["successes"] == 1 and loop["difference"] == pytest.approx(0.5)
    # Wilson 95% for 3 of 4 worked by hand: (p + z^2/2n -/+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)
    z, n, p = 1.959963984540054, 4, 0.75
    centre, half = p + z * z / (2 * n), z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    expected = ((centre - half) / (1 + z * z / n), (centre + half) / (1 + z * z / n))
    assert loop["right"]["interval"] == pytest.approx(expected)


def _result(method: str, ratio: float, same_noise: float, closed_loop: dict | None):
    from framework.results.demo_use import DemoUse

    return DemoUse(
        f"grid/method={method}",
        method,
        10,
        8,
        8,
        0.5,
        0.5 * ratio,
        0.5 * same_noise,
        ratio,
        same_noise,
        closed_loop,
    )


def test_the_figure_draws_each_run_s_ratios_and_its_closed_loop_success_with_intervals() -> None:
    from framework.results.demo_use import demo_use_figure

    assert demo_use_figure([]) is None
    loop = {
        "right": {"successes": 3, "episodes": 4, "rate": 0.75, "interval": (0.30, 0.95)},
        "swapped": {"successes": 1, "episodes": 4, "rate": 0.25, "interval": (0.05, 0.70)},
        "difference": 0.5,
    }
    figure = demo_use_figure([_result("follows", 3.0, 2.5, loop), _result("ignores", 1.0, 0.0, None)])
    opened, closed = figure.axes
    ratios, same_noise = (list(c) for c in opened.containers)
    assert [b.get_height() for b in ratios] == pytest.approx([3.0, 1.0])
    assert [b.get_height() for b in same_noise] == pytest.approx([2.5, 0.0])
    assert [t.get_text() for t in opened.get_xticklabels()] == ["follows", "ignores"]  # methods differ
    assert [line.get_ydata()[0] for line in opened.get_lines()] == [1.0]  # the demo-ignored level
    right, swapped = (c for c in closed.containers if hasattr(c, "patches"))
    assert [b.get_height() for b in right] + [b.get_height() for b in swapped] == pytest.approx([75.0, 25.0])
    # the error bar of the right demos spans the Wilson interval given, 30% to 95%
    segments = right.errorbar.lines[2][0].get_segments()
    assert [(s[0][1], s[1][1]) for s in segments] == [pytest.approx((30.0, 95.0))]
    assert [t.get_text() for t in closed.get_xticklabels()] == ["follows"]  # only the run with both evals


def test_runs_of_one_method_are_labelled_by_run_and_an_infinite_ratio_is_left_out(tmp_path) -> None:
    from framework.results.demo_use import demo_use_figure, plot_demo_use

    results = [
        _result("seetraceact", float("inf"), float("inf"), None),
        _result("seetraceact", 2.0, 1.0, None),
    ]
    (opened,) = demo_use_figure(results).axes  # no closed loop: one panel
    assert [t.get_text() for t in opened.get_xticklabels()] == ["grid/method=seetraceact"] * 2
    heights = [b.get_height() for b in opened.containers[0]]
    assert np.isnan(heights[0]) and heights[1] == 2.0
    assert plot_demo_use(results, tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    assert plot_demo_use([], tmp_path / "none.png") is None and not (tmp_path / "none.png").exists()
