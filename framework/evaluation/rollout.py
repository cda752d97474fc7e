"""The rollout loop: environment workers step episodes, the policy plans their chunks in batches.

Each worker runs one episode at a time. Whenever workers wait for a chunk, their observations are
stacked and :meth:`framework.inference.BatchedPolicy.predict` runs once for all of them; each worker then
executes the first ``executed_steps`` actions (fewer near the step limit). The demo of an episode is
encoded once, when its session starts. A worker whose environment raised reports the episode as failed
and goes on; a worker process that died fails its episode and is replaced.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from framework.core.benchmark import EvalEpisode
from framework.core.errors import DcvlaError, InvalidInputError
from framework.evaluation.demos import DemoSource, episode_names
from framework.evaluation.workers import InlineWorker, ProcessWorker, Worker, WorkerDied, wait_ready
from framework.inference import BatchedPolicy, EpisodeSession

MAX_DEATHS_IN_A_ROW = 3  # worker deaths with no episode ending normally in between: the evaluation stops


@dataclass
class EpisodeResult:
    """How one episode ended."""

    episode: EvalEpisode
    success: bool
    steps: int  # control steps executed
    failure: str | None  # None, "timeout" or "error: <Type>: <message>"
    wall_s: float  # seconds from its start to its end
    frames: np.ndarray | None = None  # (T + 1, V, H, W, 3) uint8 views, recorded episodes only
    traces: list[tuple[int, dict[str, np.ndarray]]] = field(default_factory=list)  # (first step, traces)


@dataclass
class _Active:
    episode: EvalEpisode
    session: EpisodeSession
    started: float
    steps: int = 0
    traces: list[tuple[int, dict[str, np.ndarray]]] = field(default_factory=list)


class Rollouts:
    """Runs evaluation episodes with a batched policy and a pool of environment workers.

    Args:
        policy: The trained policy.
        demos: The demos conditioning the episodes.
        cameras: Env cameras in the policy's order.
        image_size: Side of the rendered images.
        workers: Environment workers (1: in this process).
        executed_steps: Actions of each chunk executed before re-planning.
        draw_traces: Ask the policy for predicted traces while recording an episode.
        make_env: Environment factory of the workers (the benchmark's ``env_factory()``).
        state_dim: The policy's state size (checked against the env's).
        action_dim: The policy's action size (checked against the env's).
    """

    def __init__(
        self,
        policy: BatchedPolicy,
        demos: DemoSource,
        cameras: Sequence[str],
        image_size: int,
        workers: int,
        executed_steps: int,
        draw_traces: bool,
        make_env: Callable[..., Any],
        state_dim: int,
        action_dim: int,
    ) -> None:
        self.policy = policy
        self.demos = demos
        self.cameras = tuple(cameras)
        self.image_size = image_size
        self.num_workers = workers
        self.executed_steps = executed_steps
        self.draw_traces = draw_traces
        self.make_env = make_env
        self.state_dim, self.action_dim = state_dim, action_dim
        self.control_steps = 0  # executed by this object's episodes (throughput)
        self.restarts = 0  # worker processes replaced after dying
        self._deaths_in_a_row = 0  # worker deaths with no episode ending normally in between

    def _new_worker(self) -> Worker:
        kind = InlineWorker if self.num_workers == 1 else ProcessWorker
        return kind(self.cameras, self.image_size, self.make_env)

    def run(
        self,
        episodes: Sequence[EvalEpisode],
        on_done: Callable[[EpisodeResult], None],
        stop: Callable[[], bool] | None = None,
    ) -> bool:
        """Run ``episodes``; ``on_done`` gets each result as its episode ends (in completion order).

        Args:
            episodes: The episodes to run.
            on_done: Called with each result.
            stop: Asked before each round of waiting for workers (at least once per chunk); once it says
                True, the run returns without starting another episode and without results for the
                episodes in flight.

        Returns:
            Whether every episode ran (False: ``stop`` ended the run).
        """
        pending = deque(episodes)
        idle = [self._new_worker() for _ in range(min(self.num_workers, len(pending)))]
        active: dict[Worker, _Active] = {}
        try:
            while pending or active:
                if stop is not None and stop():
                    return False
                while idle and pending:
                    worker = idle.pop()
                    active[worker] = self._start(worker, pending.popleft())
                waiting = []
                for worker in wait_ready(list(active)):
                    state = active[worker]
                    try:
                        kind, payload = worker.recv()
                    except WorkerDied as exc:
                        if stop is not None and stop():  # died of the signal that stops us (at its start-up)
                            return False
                        del active[worker]
                        worker.close()
                        self._died(exc)
                        if pending:
                            idle.append(self._new_worker())
                        on_done(
                            self._result(state, {"success": False, "failure": f"error: WorkerDied: {exc}"})
                        )
                        continue
                    if kind == "obs":
                        self._check(payload, state.episode)
                        state.steps = payload["steps"]
                        waiting.append((worker, payload))
                    else:
                        self._deaths_in_a_row = 0
                        del active[worker]
                        idle.append(worker)
                        on_done(self._result(state, payload))
                if waiting:
                    self._plan(waiting, active)
            return True
        finally:
            for worker in [*idle, *active]:
                worker.close()

    def _died(self, exc: WorkerDied) -> None:
        """Count a death; several in a row (no episode ending normally in between) stop the evaluation."""
        self.restarts += 1
        self._deaths_in_a_row += 1
        if self._deaths_in_a_row >= MAX_DEATHS_IN_A_ROW:
            raise DcvlaError(
                f"{self._deaths_in_a_row} environment worker processes died in a row, no episode in between "
                f"ended normally ({exc}); check that the env runs in a fresh process (--workers 1 shows its "
                "error)"
            )

    def _start(self, worker: Worker, episode: EvalEpisode) -> _Active:
        demo = self.demos.demo(episode.demo_episode, episode_names(episode))
        session = self.policy.start(
            episode.instruction, demo.frames, demo.episode, demo.episode_length, seed=episode.noise_seed
        )
        job = {
            "task": episode.task,
            "seed": episode.seed,
            "initial_state": episode.initial_state,
            "max_steps": episode.max_steps,
            "record": episode.record_video,
        }
        state = _Active(episode, session, time.perf_counter())
        worker.send(("reset", job))
        return state

    def _plan(self, waiting: list[tuple[Worker, dict[str, Any]]], active: dict[Worker, _Active]) -> None:
        states = [active[w] for w, _ in waiting]
        counts = [min(self.executed_steps, s.episode.max_steps - s.steps) for s in states]
        images = np.stack([p["images"] for _, p in waiting])
        obs_states = np.stack([p["state"] for _, p in waiting])
        sessions = [s.session for s in states]
        want_traces = self.draw_traces and any(s.episode.record_video for s in states)
        if want_traces:
            actions, traces = self.policy.predict(sessions, images, obs_states, counts, return_traces=True)
        else:
            actions, traces = self.policy.predict(sessions, images, obs_states, counts), [None] * len(states)
        for (worker, _), state, chunk, n, trace in zip(waiting, states, actions, counts, traces, strict=True):
            if trace is not None and state.episode.record_video:
                state.traces.append((state.steps, trace))
            worker.send(("act", chunk[:n]))

    def _check(self, obs: dict[str, Any], episode: EvalEpisode) -> None:
        state_dim, action_dim = obs["state"].shape[0], obs["action_dim"]
        if state_dim != self.state_dim or action_dim != self.action_dim:
            raise InvalidInputError(
                f"{episode.task}: the policy was trained on state dim {self.state_dim} (data.state_key) and "
                f"action dim {self.action_dim}; the environment gives state dim {state_dim} and takes action "
                f"dim {action_dim}"
            )

    def _result(self, state: _Active, payload: dict[str, Any]) -> EpisodeResult:
        steps = int(payload.get("steps", state.steps))
        self.control_steps += steps
        return EpisodeResult(
            episode=state.episode,
            success=bool(payload["success"]),
            steps=steps,
            failure=payload["failure"],
            wall_s=time.perf_counter() - state.started,
            frames=payload.get("frames"),
            traces=state.traces,
        )
