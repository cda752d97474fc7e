"""dcvla's GR00T N1.5 beside lerobot 0.4.4's in ONE process, on the parity venv's torch.

``dcvla bench peer`` runs each side in its own environment, so its ratios include the two torch builds
(dcvla's CPU wheel, the parity venv's torch 2.9.1). This script takes the build out: it builds both
subjects of the bench (``framework.perf.peer_dcvla.DcvlaSubject`` and ``peer_gr00t_n15.Subject``, same
dims, batch, token ids, threads) in the parity venv's interpreter and times them interleaved round by
round, as the bench does. A ratio that differs from the bench's is the torch build's share.

Run from the repository root (the parity venv needs pydantic, which ``scripts/setup_parity_env.sh``
installs)::

    $DCVLA_PARITY_VENV/bin/python scripts/parity/peer_same_torch.py --size medium --out same_torch.json
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import torch

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from framework.perf.peer import PeerBenchConfig  # noqa: E402
from framework.perf.peer_dcvla import DcvlaSubject  # noqa: E402


def load_peer_module() -> Any:
    """``scripts/parity/peer_gr00t_n15.py`` as a module (it is a script, not a package member)."""
    path = Path(__file__).with_name("peer_gr00t_n15.py")
    spec = importlib.util.spec_from_file_location("peer_gr00t_n15", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def time_interleaved(
    subjects: dict[str, Any], rounds: int, iters: int, warmup: int
) -> dict[str, dict[str, list[float]]]:
    """Seconds per iteration of each figure and side; the side that goes first alternates per round."""
    times = {figure: {side: [] for side in subjects} for figure in ("train", "chunk")}
    order = list(subjects)
    for round_index in range(warmup + rounds):
        sides = order if round_index % 2 == 0 else order[::-1]
        for figure in ("train", "chunk"):
            for side in sides:
                work = subjects[side].train_step if figure == "train" else subjects[side].chunk
                for _ in range(iters):
                    start = time.perf_counter()
                    work()
                    if round_index >= warmup:
                        times[figure][side].append(time.perf_counter() - start)
    return times


def main() -> int:
    """Build both subjects, time them, print and optionally write the medians and speedups."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", default="medium", help="dcvla backbone preset (small, medium)")
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--iters", type=int, default=2)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--out", type=Path, help="JSON with every iteration's time")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    request = PeerBenchConfig(sizes=(args.size,)).setup_request(args.size, args.threads)
    dcvla = DcvlaSubject(request)
    lerobot = load_peer_module().Subject(
        {
            **request,
            "dims": dcvla.dims,
            "input_ids": dcvla.input_ids,
            "image_token_index": dcvla.image_token_index,
        }
    )
    times = time_interleaved({"dcvla": dcvla, "lerobot": lerobot}, args.rounds, args.iters, args.warmup)
    result = {"torch": torch.__version__, "size": args.size, "threads": args.threads, "figures": {}}
    for figure, sides in times.items():
        medians = {side: statistics.median(values) for side, values in sides.items()}
        speedup = medians["lerobot"] / medians["dcvla"]
        result["figures"][figure] = {"median_s": medians, "speedup": speedup, "times_s": sides}
        print(
            f"{args.size} {figure}: dcvla {medians['dcvla'] * 1e3:.0f} ms,"
            f" lerobot {medians['lerobot'] * 1e3:.0f} ms, speedup {speedup:.3f}"
            f" (torch {torch.__version__}, one process)"
        )
    if args.out:
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
