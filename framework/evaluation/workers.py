"""Environment workers: each runs one benchmark episode at a time and executes the action chunks it is sent.

Protocol (messages are tuples; replies are ``(kind, payload)``):

* ``("reset", job)`` with ``job = {"task", "seed", "initial_state", "max_steps", "record"}`` -> ``("obs",
  obs)`` or ``("done", result)``;
* ``("act", actions)`` with ``actions`` ``(n, A)`` float32 -> executes them one by one, stopping early at
  success or at the step limit -> ``("obs", obs)`` (waits for the next chunk) or ``("done", result)``.

``obs = {"images": (V, 3, H, W) uint8 in the policy's camera order, "state": (S,) float32, "steps": int,
"action_dim": int}``; ``result = {"success": bool, "steps": int, "failure": None | "timeout" | "error:
<Type>: <message>", "frames": (T + 1, V, H, W, 3) uint8 or None}`` (``frames`` only for recorded
episodes: the views before every step and after the last). An env whose ``step`` takes ``render=False``
(:class:`~framework.benchmarks.tabletop.env.TabletopEnv`) renders only the last step of each chunk,
unless the episode is recorded (rendering does not touch the physics). An exception of the environment
ends the episode with its ``error:`` failure and the environment is rebuilt for the next one.

:class:`InlineWorker` runs the environment in this process (``--workers 1``); :class:`ProcessWorker` in a
spawned process (MuJoCo's GL contexts do not survive a fork), whose death surfaces as :class:`WorkerDied`;
such a process ignores SIGINT and SIGTERM (the main process stops the evaluation and closes it).
This module imports neither torch nor robosuite (the worker processes import only what the env needs).
"""

from __future__ import annotations

import contextlib
import inspect
import multiprocessing
import signal
import time
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

import numpy as np

MAX_MESSAGE = 500  # characters of an exception message kept in a failure
REPLY_TIMEOUT_S = 600.0  # a worker silent this long on one reset or one chunk is hung (killed)


class WorkerDied(RuntimeError):
    """An environment worker process ended without replying."""


def describe_error(exc: BaseException) -> str:
    """``"error: <Type>: <message>"`` (first line, at most MAX_MESSAGE characters)."""
    text = str(exc).strip().splitlines()
    return f"error: {type(exc).__name__}: {(text[0] if text else '')[:MAX_MESSAGE]}"


class EpisodeRunner:
    """Runs the protocol's episodes; keeps one environment (of the current task) between episodes.

    Args:
        cameras: Env cameras in the policy's order.
        image_size: Side of the rendered images.
        make_env: ``make_env(task, cameras, image_size)`` builds an environment (picklable for processes).
    """

    def __init__(self, cameras: Sequence[str], image_size: int, make_env: Callable[..., Any]) -> None:
        self.cameras = tuple(cameras)
        self.image_size = image_size
        self.make_env = make_env
        self.env: Any = None
        self.task: str | None = None
        self.job: dict[str, Any] = {}
        self.steps = 0
        self.frames: list[np.ndarray] | None = None
        self.skip_render = False  # the env's step takes render=False (TabletopEnv): render chunk ends only

    def handle(self, message: tuple) -> tuple[str, dict[str, Any]]:
        """Answer one protocol message."""
        kind = message[0]
        try:
            if kind == "reset":
                return self._reset(message[1])
            if kind == "act":
                return self._act(np.asarray(message[1], np.float32))
        except Exception as exc:  # the env failed (e.g. MuJoCo instability): this episode fails, others go on
            self._drop_env()
            return "done", self._result(False, describe_error(exc))
        raise ValueError(f"unknown worker message {kind!r}")

    def _reset(self, job: dict[str, Any]) -> tuple[str, dict[str, Any]]:
        self.job, self.steps = job, 0
        self.frames = [] if job.get("record") else None
        if self.env is None or self.task != job["task"]:
            self._drop_env()
            self.env = self.make_env(job["task"], self.cameras, self.image_size)
            self.task = job["task"]
            self.skip_render = "render" in inspect.signature(self.env.step).parameters
        state = {k: np.asarray(v) for k, v in job["initial_state"].items()}
        obs, info = self.env.reset(seed=int(job["seed"]), options={"object_state": state})
        self._record(obs)
        return self._after(obs, bool(info.get("success", False)))

    def _act(self, actions: np.ndarray) -> tuple[str, dict[str, Any]]:
        if self.env is None:
            raise RuntimeError("act before reset")
        obs, success = None, False
        for k, action in enumerate(actions):
            if self.skip_render and self.frames is None and k < len(actions) - 1:
                obs, _, _, _, info = self.env.step(action, render=False)  # images only where the policy looks
            else:
                obs, _, _, _, info = self.env.step(action)
            self.steps += 1
            self._record(obs)
            success = bool(info["success"])
            if success or self.steps >= self.job["max_steps"]:
                break
        if obs is None:
            raise ValueError("an empty action chunk")
        return self._after(obs, success)

    def _after(self, obs: dict[str, Any], success: bool) -> tuple[str, dict[str, Any]]:
        if success:
            return "done", self._result(True, None)
        if self.steps >= self.job["max_steps"]:
            return "done", self._result(False, "timeout")
        images = np.stack([obs["images"][c] for c in self.cameras]).transpose(0, 3, 1, 2)
        return "obs", {
            "images": np.ascontiguousarray(images),
            "state": np.asarray(obs["state"], np.float32),
            "steps": self.steps,
            "action_dim": int(self.env.action_space.shape[0]),
        }

    def _record(self, obs: dict[str, Any]) -> None:
        if self.frames is not None:
            self.frames.append(np.stack([obs["images"][c] for c in self.cameras]))

    def _result(self, success: bool, failure: str | None) -> dict[str, Any]:
        frames = np.stack(self.frames) if self.frames else None
        self.frames = None
        return {"success": success, "steps": self.steps, "failure": failure, "frames": frames}

    def _drop_env(self) -> None:
        env, self.env, self.task = self.env, None, None
        if env is not None:
            with contextlib.suppress(Exception):  # a broken simulator may not close cleanly; it is dropped
                env.close()

    def close(self) -> None:
        """Close the environment."""
        self._drop_env()


class InlineWorker:
    """A worker in this process: each message is answered when sent."""

    def __init__(self, cameras: Sequence[str], image_size: int, make_env: Callable[..., Any]) -> None:
        self.runner = EpisodeRunner(cameras, image_size, make_env)
        self._reply: tuple[str, dict[str, Any]] | None = None
        self.waitables: tuple = ()

    def send(self, message: tuple) -> None:
        """Answer ``message`` now (the reply waits for :meth:`recv`)."""
        self._reply = self.runner.handle(message)

    def ready(self) -> bool:
        """Whether a reply is waiting."""
        return self._reply is not None

    def recv(self) -> tuple[str, dict[str, Any]]:
        """The reply to the last message."""
        reply, self._reply = self._reply, None
        assert reply is not None, "recv without a message"
        return reply

    def close(self) -> None:
        """Close the environment."""
        self.runner.close()


def _worker_main(
    conn: Connection, cameras: Sequence[str], image_size: int, make_env: Callable[..., Any]
) -> None:
    # Ctrl-C and SIGTERM are the main process's: it stops the evaluation and closes the workers. SLURM's
    # time limit and `pkill` signal every process, this one too; dying of it, the worker's episode would
    # be recorded as a failure ("WorkerDied") before the main process stopped. The main process ends a
    # worker with "close", by closing the pipe (EOF) or, if it hangs, with SIGKILL.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    runner = EpisodeRunner(cameras, image_size, make_env)
    try:
        while True:
            try:
                message = conn.recv()
            except EOFError:
                break
            if message[0] == "close":
                break
            conn.send(runner.handle(message))
    finally:
        runner.close()


class ProcessWorker:
    """A worker in a spawned process, talking over a pipe.

    A worker that has not answered within ``reply_timeout_s`` (a hung simulator or renderer) is
    killed, and reads as a dead one: its episode fails, a fresh process takes its place.

    Args:
        cameras: Cameras to render.
        image_size: Rendered image side.
        make_env: Environment factory (:meth:`framework.core.benchmark.Benchmark.env_factory`).
        reply_timeout_s: Longest wait for one reply (a reset or one chunk's steps).
    """

    def __init__(
        self,
        cameras: Sequence[str],
        image_size: int,
        make_env: Callable[..., Any],
        reply_timeout_s: float = REPLY_TIMEOUT_S,
    ) -> None:
        context = multiprocessing.get_context("spawn")  # MuJoCo's GL contexts do not survive a fork
        self.conn, child = context.Pipe()
        self.process = context.Process(
            target=_worker_main, args=(child, tuple(cameras), image_size, make_env), daemon=True
        )
        self.process.start()
        child.close()  # the child's end lives in the child only, so its death reads as EOF here
        self._broken = False
        self.reply_timeout_s = reply_timeout_s
        self._sent_at: float | None = None
        self.waitables = (self.conn, self.process.sentinel)

    def send(self, message: tuple) -> None:
        """Send ``message`` (a dead process shows up at :meth:`recv`)."""
        self._sent_at = time.monotonic()
        try:
            self.conn.send(message)
        except OSError:
            self._broken = True

    def _overdue(self) -> bool:
        return self._sent_at is not None and time.monotonic() - self._sent_at > self.reply_timeout_s

    def ready(self) -> bool:
        """Whether a reply, the process's death or an overdue reply is waiting."""
        return self._broken or self.conn.poll() or not self.process.is_alive() or self._overdue()

    def recv(self) -> tuple[str, dict[str, Any]]:
        """The reply to the last message.

        Raises:
            WorkerDied: The process ended (killed, crashed, ``os._exit``) without replying, or did not
                reply within ``reply_timeout_s`` (then it is killed).
        """
        if not self._broken:
            try:
                if self.conn.poll() or (self.process.is_alive() and not self._overdue()):
                    reply = self.conn.recv()
                    self._sent_at = None
                    return reply
            except (EOFError, OSError):
                pass
        if self.process.is_alive() and self._overdue():
            self.process.kill()  # SIGKILL: the worker ignores SIGTERM
            self.process.join(timeout=10)
            raise WorkerDied(
                f"environment worker process did not reply within {self.reply_timeout_s:g} s (hung); killed"
            )
        self.process.join(timeout=10)
        raise WorkerDied(f"environment worker process died (exit code {self.process.exitcode})")

    def close(self) -> None:
        """Stop the process (asking first, then killing it)."""
        if self.process.is_alive():
            with contextlib.suppress(OSError):
                self.conn.send(("close",))
            self.process.join(timeout=10)
            if self.process.is_alive():
                self.process.kill()
                self.process.join(timeout=5)
        self.conn.close()


Worker = InlineWorker | ProcessWorker


def wait_ready(workers: Sequence[Worker]) -> list[Worker]:
    """The workers with a reply (or a death) waiting, blocking until there is at least one."""
    while True:
        ready = [w for w in workers if w.ready()]
        if ready or not workers:
            return ready
        wait([obj for w in workers for obj in w.waitables], timeout=5.0)
