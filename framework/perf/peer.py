"""``dcvla bench peer``: dcvla's GR00T N1.5 beside lerobot 0.4.4's, round by round, in two processes.

Two long-lived worker processes, each timing its own work: :mod:`framework.perf.peer_dcvla` in dcvla's
environment and ``scripts/parity/peer_gr00t_n15.py`` in the parity venv (``DCVLA_PARITY_VENV``, made by
``scripts/setup_parity_env.sh``; it never imports dcvla). Both get the same dimensions (dcvla's preset,
sent to lerobot's worker field by field), batch, views, token ids (dcvla's prompt), precision and thread
count. They are driven over pipes (one JSON line per request and per reply), so only one of them works
at a time; each round runs K training steps on one side, then K on the other, then K action chunks on each,
and the side that goes first alternates from round to round, so that a machine whose load drifts hits
both alike. Figures: the median over every timed iteration, and ``dcvla_over_lerobot`` (dcvla time /
lerobot time: below 1 is faster) with its inverse ``speedup`` (lerobot time / dcvla time: the target is
``>= 1.0``).
"""

from __future__ import annotations

import contextlib
import json
import os
import statistics
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from framework.core.errors import DcvlaError, InvalidInputError
from framework.perf.line_process import LineProcess
from framework.perf.measure import ratio

SIDES = ("dcvla", "lerobot")
FIGURES = ("train", "chunk")  # training step (forward + backward + AdamW); action chunk (VLM + K steps)
TARGETS = {"speedup": 1.0}  # lerobot time / dcvla time, every figure
VENV_VAR = "DCVLA_PARITY_VENV"
DEFAULT_VENV = Path.home() / ".cache" / "dcvla" / "parity-venv"  # scripts/setup_parity_env.sh's default
REPO = Path(__file__).resolve().parents[2]
PEER_SCRIPT = REPO / "scripts" / "parity" / "peer_gr00t_n15.py"
REPLY_TIMEOUT_S = 1800.0  # longest wait for one reply (building `medium` and K steps on a loaded CPU)


@dataclass(frozen=True)
class PeerBenchConfig:
    """Sizes of one ``bench peer`` run.

    Attributes:
        sizes: Backbone presets (``backbones/gr00t_n15/dims.py``), one after the other.
        rounds: Timed rounds per size.
        iters: Iterations K of each figure per side per round.
        warmup: Untimed rounds first (per size).
        batch_size: Samples per training step and per chunk.
        views: Camera views per sample.
        threads: torch threads of both workers (None: this process's ``torch.get_num_threads()``).
        precision: ``fp32`` or ``bf16`` (CPU bf16 autocast on both sides).
        num_steps: Euler steps of one action chunk.
        horizon: Action chunk length H.
        max_state_dim: Padded state width.
        max_action_dim: Padded action width.
        state_dim: Real state width.
        action_dim: Real action width.
        embodiment_id: Projector slot used.
        seed: Parameter and input seed.
    """

    sizes: tuple[str, ...] = ("small", "medium")
    rounds: int = 3
    iters: int = 2
    warmup: int = 1
    batch_size: int = 4
    views: int = 2
    threads: int | None = None
    precision: str = "fp32"
    num_steps: int = 4
    horizon: int = 16
    max_state_dim: int = 64
    max_action_dim: int = 32
    state_dim: int = 9
    action_dim: int = 7
    embodiment_id: int = 31
    seed: int = 0

    def setup_request(self, size: str, threads: int) -> dict[str, Any]:
        """The ``setup`` request both workers get for ``size`` (lerobot's gets dcvla's dims and ids too)."""
        return {
            "cmd": "setup",
            "size": size,
            "batch": self.batch_size,
            "views": self.views,
            "threads": threads,
            "precision": self.precision,
            "num_steps": self.num_steps,
            "horizon": self.horizon,
            "max_state_dim": self.max_state_dim,
            "max_action_dim": self.max_action_dim,
            "state_dim": self.state_dim,
            "action_dim": self.action_dim,
            "embodiment_id": self.embodiment_id,
            "seed": self.seed,
        }


def parity_python(venv: str | Path | None = None) -> Path:
    """The parity venv's python: ``venv``, else ``$DCVLA_PARITY_VENV``, else the setup script's default.

    Raises:
        InvalidInputError: The venv has no ``bin/python``.
    """
    chosen = Path(venv or os.environ.get(VENV_VAR) or DEFAULT_VENV)
    python = chosen / "bin" / "python"
    if not python.is_file():
        raise InvalidInputError(
            f"dcvla bench peer runs lerobot 0.4.4 from the parity venv, and {python} does not exist: make "
            f"the venv with `bash scripts/setup_parity_env.sh` (its default is {DEFAULT_VENV}; "
            f"{VENV_VAR}=DIR makes it elsewhere) and point {VENV_VAR} (or --venv) at it"
        )
    return python


def default_commands(venv: str | Path | None = None) -> dict[str, list[str]]:
    """The two workers' command lines: dcvla's module in this interpreter, lerobot's script in the venv."""
    if not PEER_SCRIPT.is_file():
        raise InvalidInputError(f"the lerobot worker script {PEER_SCRIPT} is missing (a checkout has it)")
    return {
        "dcvla": [sys.executable, "-m", "framework.perf.peer_dcvla"],
        "lerobot": [str(parity_python(venv)), str(PEER_SCRIPT)],
    }


def worker_env(side: str, threads: int) -> dict[str, str]:
    """Environment of one worker: the same thread count for both; only dcvla's sees the repository."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads), HF_HUB_OFFLINE="1")
    if side == "dcvla":
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    return env


class Worker:
    """One worker process answering JSON-line requests (protocol: :mod:`framework.perf.peer_dcvla`).

    Args:
        side: ``dcvla`` or ``lerobot`` (named in errors).
        argv: Its command line.
        env: Its environment.
        log: File for its stderr (quoted when it fails).
    """

    def __init__(self, side: str, argv: Sequence[str], env: dict[str, str], log: Path) -> None:
        self.side, self.log = side, log
        self._process = LineProcess(argv, env, log, f"peer-{side}-reader", cwd=str(REPO))

    def request(self, message: dict[str, Any], timeout_s: float = REPLY_TIMEOUT_S) -> dict[str, Any]:
        """Send one request and wait for its reply.

        Raises:
            DcvlaError: The worker replied with an error, exited or did not answer in ``timeout_s``
                (the message quotes the end of its stderr).
        """
        try:
            self._process.write(json.dumps(message))
        except OSError:
            reply = {"error": "no reply (the process exited or timed out)"}
        else:
            reply = self._process.receive(timeout_s)
        if "error" in reply:
            raise DcvlaError(
                f"the {self.side} peer worker failed on {message.get('cmd')!r}: {reply['error']}\n"
                f"{self.log}:\n{self._process.log_tail()}"
            )
        return reply

    def close(self, timeout_s: float = 30) -> None:
        """Ask the worker to quit (killed if it does not)."""
        self._process.close(json.dumps({"cmd": "quit"}), timeout_s)


@contextlib.contextmanager
def open_workers(commands: dict[str, list[str]], threads: int, log_dir: Path) -> Iterator[dict[str, Worker]]:
    """Both workers, started together; closed afterwards."""
    workers: dict[str, Worker] = {}
    try:
        for side in SIDES:
            workers[side] = Worker(side, commands[side], worker_env(side, threads), log_dir / f"{side}.log")
        yield workers
    finally:
        for worker in workers.values():
            worker.close()


def round_order(index: int) -> tuple[str, ...]:
    """Which side goes first in round ``index``: dcvla in even rounds, lerobot in odd ones."""
    return SIDES if index % 2 == 0 else SIDES[::-1]


@dataclass
class Samples:
    """Timed iterations of one size: ``times[figure][side]`` and the order they ran in."""

    times: dict[str, dict[str, list[float]]] = field(
        default_factory=lambda: {f: {s: [] for s in SIDES} for f in FIGURES}
    )
    schedule: list[dict[str, Any]] = field(default_factory=list)


def run_rounds(workers: dict[str, Worker], cfg: PeerBenchConfig) -> Samples:
    """Warm-up rounds (dropped), then the timed rounds, interleaved as the module docstring says."""
    samples = Samples()
    for index in range(cfg.warmup + cfg.rounds):
        timed = index >= cfg.warmup
        for figure in FIGURES:
            for side in round_order(index):
                reply = workers[side].request({"cmd": "time", "figure": figure, "iters": cfg.iters})
                if timed:
                    samples.times[figure][side].extend(float(t) for t in reply["times_s"])
                    samples.schedule.append({"round": index - cfg.warmup, "figure": figure, "side": side})
    return samples


def summarize(times: dict[str, dict[str, list[float]]]) -> dict[str, Any]:
    """Per figure: each side's median seconds, ``dcvla_over_lerobot``, ``speedup`` and whether it is met."""
    figures: dict[str, Any] = {}
    for figure, by_side in times.items():
        medians = {side: statistics.median(values) for side, values in by_side.items()}
        over = ratio(medians["dcvla"], medians["lerobot"])
        speedup = ratio(medians["lerobot"], medians["dcvla"])
        figures[figure] = {
            **{f"{side}_median_s": medians[side] for side in SIDES},
            **{f"{side}_times_s": list(by_side[side]) for side in SIDES},
            "dcvla_over_lerobot": over,
            "speedup": speedup,
            "target_met": speedup is not None and speedup >= TARGETS["speedup"],
        }
    return figures


def _info(reply: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in reply.items() if k not in ("ready", "input_ids")}


def bench_size(workers: dict[str, Worker], cfg: PeerBenchConfig, size: str, threads: int) -> dict[str, Any]:
    """Set both workers up at ``size`` (dcvla first: its dims and token ids go to lerobot), then time."""
    request = cfg.setup_request(size, threads)
    dcvla = workers["dcvla"].request(request)
    lerobot = workers["lerobot"].request(
        {
            **request,
            "dims": dcvla["dims"],
            "input_ids": dcvla["input_ids"],
            "image_token_index": dcvla["image_token_index"],
        }
    )
    samples = run_rounds(workers, cfg)
    return {
        "figures": summarize(samples.times),
        "schedule": samples.schedule,
        "sequence_length": len(dcvla["input_ids"][0]),
        "dcvla": _info(dcvla),
        "lerobot": _info(lerobot),
    }


def run_peer_bench(
    cfg: PeerBenchConfig, work_dir: Path, commands: dict[str, list[str]] | None = None
) -> dict[str, Any]:
    """Bench every size of ``cfg``; returns the JSON payload.

    Args:
        cfg: Sizes, rounds, iterations, shapes.
        work_dir: Where the workers' stderr logs go (``dcvla.log``, ``lerobot.log``).
        commands: The workers' command lines by side (None: :func:`default_commands`).
    """
    import torch

    for name, low in (("rounds", 1), ("iters", 1), ("warmup", 0), ("batch_size", 1), ("views", 1)):
        if getattr(cfg, name) < low:
            raise InvalidInputError(f"--{name.replace('_', '-')} must be >= {low}, got {getattr(cfg, name)}")
    if cfg.precision not in ("fp32", "bf16"):
        raise InvalidInputError(f"--precision must be fp32 or bf16, got {cfg.precision!r}")
    threads = cfg.threads or torch.get_num_threads()
    commands = commands or default_commands()
    work_dir.mkdir(parents=True, exist_ok=True)
    sizes: dict[str, Any] = {}
    with open_workers(commands, threads, work_dir) as workers:
        for size in cfg.sizes:
            sizes[size] = bench_size(workers, cfg, size, threads)
    return {
        "bench": "peer",
        "config": {**cfg.__dict__, "threads": threads},
        "ratio": "dcvla_over_lerobot = dcvla time / lerobot time; speedup = lerobot time / dcvla time",
        "sizes": sizes,
        "targets": TARGETS,
    }


def print_peer(payload: dict[str, Any]) -> None:
    """The peer bench's table."""
    from framework.perf.report import print_table

    rows = []
    for size, result in payload["sizes"].items():
        for figure, r in result["figures"].items():
            rows.append(
                [
                    size,
                    figure,
                    1e3 * r["dcvla_median_s"],
                    1e3 * r["lerobot_median_s"],
                    r["dcvla_over_lerobot"],
                    r["speedup"],
                    "yes" if r["target_met"] else "no",
                ]
            )
    cfg = payload["config"]
    print_table(
        f"bench peer: dcvla vs lerobot 0.4.4 GR00T N1.5, batch {cfg['batch_size']} x {cfg['views']} views, "
        f"{cfg['precision']}, {cfg['threads']} threads, {cfg['rounds']} rounds x {cfg['iters']} iters",
        ["size", "figure", "dcvla ms", "lerobot ms", "dcvla/lerobot (time)", "speedup", ">= 1.0x"],
        rows,
    )
