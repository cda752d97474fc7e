"""An oracle policy for the action path: the scripted expert's own actions, served like a trained policy's.

:class:`ExpertOracle` is a :class:`~framework.policy.Policy` stand-in that :class:`~framework.inference.
BatchedPolicy` wraps exactly as it wraps a trained one, so its actions go through the whole evaluation
path: the dataset normalizer (the oracle returns *normalized* actions; ``BatchedPolicy`` un-normalizes
them), the chunking and ``executed`` steps, the env worker processes, the camera mapping and the success
predicate. For each evaluation seed the oracle first runs the task's scripted expert from the seed's
initial state in a shadow environment of its own and records the expert's states, actions and the camera
views at every chunk start. At every chunk request it then finds the episode the request belongs to by what
the request carries (instruction, step, un-normalized state, every camera view) and answers with the
recorded actions ``t .. t + H``; the robot's state alone does not tell the seeds of a task apart (the arm
first rises the same way for all of them), the views do. Because MuJoCo is
deterministic, the evaluated episode then replays the expert exactly and succeeds where the expert did.

Anything that breaks the correspondence raises :class:`OracleMismatch` with what differed: a state that
is not the recorded state at that step (an off-by-one in the executed steps, a wrong normalizer, a state
key mix-up), camera views that are not the cameras the policy was trained on, in its order (a swap).
A request that matches two recorded episodes is an error too.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch
from torch import nn

from framework.core.method import DataRequirements
from framework.data.normalize import Normalizer

# recorded vs received state. The recorded rollout executes the normalizer's float32 round trip of each
# action (round_trip) as the evaluated one does, so the replay is exact; without it a ~1e-7 change of an
# action grew to 1e-4 (pick_coke, step 88) and 6e-3 (push_block, step 64) through the contacts
STATE_ATOL = 1e-5
IMAGE_MAD = 2.0  # mean absolute pixel difference below which a rendered view is the same view


class OracleMismatch(AssertionError):
    """A chunk request that matches no recorded expert episode."""


@dataclass
class ExpertEpisode:
    """One expert rollout from an evaluation seed (frame t: the observation before action t)."""

    task: str  # task name
    seed: int  # reset seed
    success: bool  # the expert solved it
    states: np.ndarray  # (T, S) float32
    actions: np.ndarray  # (T, A) float32
    views: dict[int, np.ndarray]  # step t -> (V, H, W, 3) uint8 camera views, in the policy's camera order


def record_experts(
    task: str,
    seeds: Sequence[int],
    cameras: Sequence[str],
    image_size: int,
    executed: Callable[[np.ndarray], np.ndarray] | None = None,
    view_every: int = 8,
) -> tuple[list[dict[str, Any]], list[ExpertEpisode]]:
    """Run ``task``'s scripted expert from each seed's layout in one fresh env of this process.

    Args:
        task: Task name.
        seeds: Reset seeds.
        cameras: Env cameras in the policy's order (``()``: physics only, no views).
        image_size: Side of the rendered images.
        executed: What the evaluated episode will execute when the oracle answers an expert action
            (:func:`round_trip`: the normalizer's float32 round trip); the rollout steps with it (and records
            the expert's action), so the evaluated episode replays it bit for bit (None: the action itself).
        view_every: Record the camera views at every this many steps (where the evaluation plans a chunk).

    Returns:
        The seeds' entries for ``eval/seeds.json`` (seed, initial object state) and the expert rollouts.
    """
    from framework.benchmarks.tabletop.env import TabletopEnv
    from framework.benchmarks.tabletop.experts import make_expert

    env = TabletopEnv(task, robot="panda", cameras=tuple(cameras), image_size=image_size)
    entries, episodes = [], []
    try:
        for seed in seeds:
            env.reset(seed=seed)
            initial = env.object_state()
            obs, _ = env.reset(seed=seed, options={"object_state": initial})  # as the eval worker resets
            views = {0: np.stack([obs["images"][c] for c in cameras])} if cameras else {}
            expert = make_expert(env)
            states, actions, success = [], [], False
            for _ in range(env.spec_task.max_steps):
                action = np.asarray(expert.act(obs), np.float32)  # what the oracle will answer
                states.append(np.asarray(obs["state"], np.float32))
                actions.append(action)
                step = action if executed is None else executed(action)
                render = bool(cameras) and len(states) % view_every == 0  # obs t + 1 starts a chunk
                obs, _, terminated, truncated, info = env.step(step, render=render)
                if render:
                    views[len(states)] = np.stack([obs["images"][c] for c in cameras])
                success = bool(info["success"])
                if terminated or truncated or expert.done:
                    break
            entries.append(
                {"seed": seed, "initial_state": {k: np.asarray(v).tolist() for k, v in initial.items()}}
            )
            episodes.append(ExpertEpisode(task, seed, success, np.stack(states), np.stack(actions), views))
    finally:
        env.close()
    return entries, episodes


class NoDemoMethod:
    """The "method" of a stand-in policy: it reads no demonstration."""

    def data_requirements(self) -> DataRequirements:
        """No demo, no extra features."""
        return DataRequirements()

    def cacheable_demo_encoder(self) -> None:
        """No demo encoder."""
        return None


class ExpertOracle(nn.Module):
    """Answers chunk requests with the recorded expert actions of the episode each request belongs to.

    Args:
        episodes: The expert rollouts of the evaluation seeds (:func:`record_experts`).
        instructions: ``{instruction: task}``.
        normalizer: The normalizer ``BatchedPolicy`` uses (actions are returned normalized with it).
        action_horizon: H, actions per chunk.
        max_action_dim: Width of the noise ``BatchedPolicy`` draws.
    """

    def __init__(
        self,
        episodes: Sequence[ExpertEpisode],
        instructions: Mapping[str, str],
        normalizer: Normalizer,
        action_horizon: int = 16,
        max_action_dim: int = 32,
    ) -> None:
        super().__init__()
        self.episodes = list(episodes)
        self.instructions = dict(instructions)
        self.normalizer = normalizer
        self.method = NoDemoMethod()
        self.backbone = SimpleNamespace(
            config=SimpleNamespace(action_horizon=action_horizon, max_action_dim=max_action_dim)
        )
        self.requests: list[tuple[str, int, int]] = []  # (task, seed, t) of every answered request

    def _match(self, instruction: str, t: int, state: np.ndarray, views: np.ndarray) -> ExpertEpisode:
        task = self.instructions.get(instruction)
        candidates = [e for e in self.episodes if e.task == task and t < len(e.states)]
        hwc = views.transpose(0, 2, 3, 1)
        close = [
            e
            for e in candidates
            if np.allclose(e.states[t], state, atol=STATE_ATOL)
            and t in e.views  # the robot's state alone does not tell seeds apart (same first phase)
            and _view_error(e.views[t], hwc).max() < IMAGE_MAD
        ]
        if len(close) != 1:
            detail = [
                f"seed {e.seed}: max state error {np.abs(e.states[t] - state).max():.2e}"
                + (
                    f", view error (expected i, got j): {np.round(_cross_view_error(e.views[t], views))}"
                    if t in e.views
                    else f", no views recorded at step {t}"
                )
                for e in candidates
            ]
            raise OracleMismatch(
                f"a chunk request ({task or instruction!r}, step {t}) matches {len(close)} recorded expert "
                "episodes (expected 1): "
                f"{'; '.join(detail) or 'no episode of this task is that long'}"
            )
        return close[0]

    @torch.no_grad()
    def predict_actions(
        self, batch: dict[str, Any], noise: torch.Tensor | None = None, **_: Any
    ) -> torch.Tensor:
        """``(B, H, A)`` normalized actions: the matched episodes' recorded actions from step ``t``."""
        horizon = int(self.backbone.config.action_horizon)
        states = self.normalizer.unnormalize("observation.state", batch["state"].cpu().numpy())
        out = []
        for i, instruction in enumerate(batch["instruction"]):
            t = int(batch["frame_index"][i])
            episode = self._match(instruction, t, states[i], batch["images"][i].cpu().numpy())
            self.requests.append((episode.task, episode.seed, t))
            chunk = episode.actions[t : t + horizon]
            if len(chunk) < horizon:  # past the expert's end (the episode has ended by then if it succeeded)
                chunk = np.concatenate([chunk, np.zeros((horizon - len(chunk), chunk.shape[1]), np.float32)])
            out.append(self.normalizer.normalize("action", chunk))
        return torch.as_tensor(np.stack(out), dtype=torch.float32)


def _view_error(expected: np.ndarray, got: np.ndarray) -> np.ndarray:
    """Mean absolute pixel difference per view, ``(V,)``."""
    return np.abs(expected.astype(np.float32) - got.astype(np.float32)).mean(axis=(1, 2, 3))


def _cross_view_error(expected: np.ndarray, got_chw: np.ndarray) -> np.ndarray:
    """``(V, V)``: expected view i against received view j (a swap shows as a small off-diagonal)."""
    got = got_chw.transpose(0, 2, 3, 1).astype(np.float32)
    ref = expected.astype(np.float32)
    return np.abs(ref[:, None] - got[None]).mean(axis=(2, 3, 4))


def round_trip(normalizer: Normalizer) -> Callable[[np.ndarray], np.ndarray]:
    """The action a worker executes when the oracle answers ``action``: normalized to float32 by the oracle,
    un-normalized by :class:`~framework.inference.BatchedPolicy` (elementwise, so per action as per chunk)."""

    def executed(action: np.ndarray) -> np.ndarray:
        normalized = normalizer.normalize("action", np.asarray(action, np.float32)[None]).astype(np.float32)
        return normalizer.unnormalize("action", normalized).astype(np.float32)[0]

    return executed


def expert_normalizer(episodes: Sequence[ExpertEpisode]) -> Normalizer:
    """A min-max normalizer of state and action over the expert rollouts (as training computes one)."""
    from framework.data.stats import feature_stats

    stats = {
        "observation.state": feature_stats(np.concatenate([e.states for e in episodes])),
        "action": feature_stats(np.concatenate([e.actions for e in episodes])),
    }
    return Normalizer(stats, {"observation.state": "min_max", "action": "min_max"})
