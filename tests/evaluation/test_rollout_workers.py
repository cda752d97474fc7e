"""The rollout loop with worker processes, on a simulator-free env and a stub policy: a dead worker
fails its episode and is replaced, results do not depend on the number of workers, workers that cannot
start stop the evaluation, a SIGTERM sent to a worker does not end it, a stop request drops the episodes in
flight."""

from __future__ import annotations

import functools
import multiprocessing
import os
import signal
import time
from collections.abc import Sequence
from types import SimpleNamespace

import numpy as np
import pytest

from framework.core.benchmark import EvalEpisode
from framework.core.errors import DcvlaError
from framework.evaluation.demos import Demo
from framework.evaluation.rollout import Rollouts
from framework.evaluation.workers import ProcessWorker, WorkerDied, wait_ready
from tests.evaluation.helpers import fake_env

H, A = 4, 7


class StubPolicy:
    """Zero actions; records every predict call's batch size."""

    action_horizon = H

    def __init__(self) -> None:
        self.batches: list[int] = []

    def start(self, instruction, frames, episode, length, seed):
        return SimpleNamespace(seed=seed, step=0)

    def predict(self, sessions, images, states, executed, return_traces=False):
        assert images.shape[1:] == (2, 3, 8, 8) and states.shape[1:] == (9,)
        self.batches.append(len(sessions))
        for session, n in zip(sessions, executed, strict=True):
            session.step += n
        return np.zeros((len(sessions), H, A), np.float32)


class StubDemos:
    def demo(self, episode: int, names: Sequence[str] = ()) -> Demo:
        return Demo(None, None, None)


def _episodes(seeds: list[int]) -> list[EvalEpisode]:
    return [EvalEpisode("fake", s, s, "do it", {}, 0, 5, s, False) for s in seeds]


def _rollouts(workers: int, **env) -> tuple[Rollouts, StubPolicy]:
    policy = StubPolicy()
    rollouts = Rollouts(
        policy,
        StubDemos(),
        ("front", "wrist"),
        8,
        workers,
        3,
        False,
        functools.partial(fake_env, **env),
        9,
        A,
    )
    return rollouts, policy


def _run(seeds: list[int], workers: int, **env) -> tuple[dict[int, tuple], Rollouts, StubPolicy]:
    rollouts, policy = _rollouts(workers, **env)
    results = []
    assert rollouts.run(_episodes(seeds), results.append) is True
    return {r.episode.seed: (r.success, r.steps, r.failure) for r in results}, rollouts, policy


def test_a_dead_worker_fails_its_episode_is_replaced_and_the_rest_match_one_worker() -> None:
    seeds = [3, 0, 1, 2, 4, 5]  # seed 3 first, so that its worker dies while episodes are pending
    inline, _, one = _run(seeds, workers=1)
    assert inline == {
        0: (True, 2, None),  # even seeds succeed after 2 + seed % 4 steps, odd ones time out at 5
        1: (False, 5, "timeout"),
        2: (True, 4, None),
        3: (False, 5, "timeout"),
        4: (True, 2, None),
        5: (False, 5, "timeout"),
    }
    assert set(one.batches) == {1}
    pooled, rollouts, two = _run(seeds, workers=2, die_on=3)
    assert pooled.pop(3) == (False, 0, "error: WorkerDied: environment worker process died (exit code 5)")
    inline.pop(3)
    assert pooled == inline and rollouts.restarts == 1
    assert max(two.batches) <= 2


def test_workers_that_keep_dying_stop_the_evaluation() -> None:
    with pytest.raises(DcvlaError, match="3 environment worker processes died in a row"):
        _run([0, 1, 2, 3, 4], workers=2, die_on=-1)


def test_a_hung_worker_is_killed_and_reads_as_dead() -> None:
    worker = ProcessWorker(("front",), 8, functools.partial(fake_env, hang_on=7), reply_timeout_s=1.0)
    try:
        job = {"task": "pick_block", "seed": 7, "initial_state": {}, "max_steps": 5, "record": False}
        worker.send(("reset", job))
        assert worker.recv()[0] == "obs"  # resets fine; its first step never returns
        worker.send(("act", np.zeros((2, A), np.float32)))
        assert wait_ready([worker]) == [worker]  # overdue counts as ready
        with pytest.raises(WorkerDied, match=r"did not reply within 1 s \(hung\); killed"):
            worker.recv()
        assert not worker.process.is_alive()
    finally:
        worker.close()


def test_a_sigterm_sent_to_a_worker_leaves_it_serving() -> None:
    """SLURM signals every process: the worker must outlive it, or its episode reads as a failure."""
    worker = ProcessWorker(("front",), 8, fake_env)
    try:
        job = {"task": "pick_block", "seed": 0, "initial_state": {}, "max_steps": 5, "record": False}
        worker.send(("reset", job))
        assert worker.recv()[0] == "obs"  # the worker's main loop runs: its signal dispositions are set
        os.kill(worker.process.pid, signal.SIGTERM)
        time.sleep(0.5)
        assert worker.process.is_alive()
        worker.send(("act", np.zeros((2, A), np.float32)))
        kind, result = worker.recv()
        assert (kind, result["success"], result["steps"]) == ("done", True, 2)  # seed 0: success at step 2
    finally:
        worker.close()
    assert not worker.process.is_alive()


@pytest.mark.parametrize("workers", [1, 2])
def test_a_stop_request_ends_the_run_without_results_for_the_episodes_in_flight(workers: int) -> None:
    rollouts, _ = _rollouts(workers)
    results = []
    assert rollouts.run(_episodes([0, 1, 2, 3]), results.append, stop=lambda: len(results) >= 1) is False
    (result,) = results  # the first episode to end; none started after it, none in flight reported
    expected = {0: (True, 2, None), 1: (False, 5, "timeout")}  # the first `workers` seeds start at once
    assert result.episode.seed < workers
    assert (result.success, result.steps, result.failure) == expected[result.episode.seed]


def test_a_worker_that_dies_while_a_stop_is_requested_is_not_recorded() -> None:
    """SIGTERM to every process can kill a worker still starting up: with the stop up, no failure is kept."""
    rollouts, _ = _rollouts(2, die_on=0)
    results = []
    stopping = lambda: not multiprocessing.active_children()  # noqa: E731 -- true once the worker is gone
    assert rollouts.run(_episodes([0]), results.append, stop=stopping) is False
    assert results == []
