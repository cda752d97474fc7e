"""dcvla's GR00T N1.5 beside lerobot 0.4.4's in ONE process, on the parity venv's torch.

``dcvla bench peer`` runs each side in its own environment, so its ratios include the two torch builds
(dcvla's CPU wheel, the parity venv's torch 2.9.1). This script takes the build out: it builds both
subjects of the bench (``framework.perf.peer_dcvla.DcvlaSubject`` and ``peer_gr00t_n15.Subject``, same
dims, batch, token ids, threads) in the parity venv's interpreter and times them with the bench's own
setup and schedule (``framework.perf.peer.bench_size`` over in-process workers that call each worker
module's ``handle``). A ratio that differs from the bench's is the torch build's share.

Run from the repository root (the parity venv needs pydantic, which ``scripts/setup_parity_env.sh``
installs)::

    $DCVLA_PARITY_VENV/bin/python scripts/parity/peer_same_torch.py --size medium --out same_torch.json
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path
from typing import Any

import torch

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from framework.perf import peer_dcvla  # noqa: E402
from framework.perf.peer import PeerBenchConfig, bench_size  # noqa: E402


def load_peer_module() -> Any:
    """``scripts/parity/peer_gr00t_n15.py`` as a module (it is a script, not a package member)."""
    path = Path(__file__).with_name("peer_gr00t_n15.py")
    spec = importlib.util.spec_from_file_location("peer_gr00t_n15", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class InProcessWorker:
    """A bench worker answered in this process: ``request`` calls the worker module's own ``handle``.

    Args:
        side: ``dcvla`` or ``lerobot`` (for error messages).
        module: ``framework.perf.peer_dcvla`` or the ``peer_gr00t_n15`` script's module.
    """

    def __init__(self, side: str, module: Any) -> None:
        self.side, self.module, self.state = side, module, {}

    def request(self, message: dict[str, Any]) -> dict[str, Any]:
        """The worker module's reply to ``message`` (raises on an ``error`` reply, as the bench's workers)."""
        reply = self.module.handle(message, self.state)
        if "error" in reply:
            raise RuntimeError(f"the {self.side} subject failed on {message.get('cmd')!r}: {reply['error']}")
        return reply


def main() -> int:
    """Time both subjects with the bench's own schedule; print and optionally write the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", default="medium", help="dcvla backbone preset (small, medium)")
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--iters", type=int, default=2)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--out", type=Path, help="JSON with every iteration's time (bench peer's layout)")
    args = parser.parse_args()

    cfg = PeerBenchConfig(sizes=(args.size,), rounds=args.rounds, iters=args.iters, warmup=args.warmup)
    workers = {
        "dcvla": InProcessWorker("dcvla", peer_dcvla),
        "lerobot": InProcessWorker("lerobot", load_peer_module()),
    }
    result = {"torch": torch.__version__, "size": args.size, "threads": args.threads}
    result.update(bench_size(workers, cfg, args.size, args.threads))  # type: ignore[arg-type]
    for figure, values in result["figures"].items():
        print(
            f"{args.size} {figure}: dcvla {values['dcvla_median_s'] * 1e3:.0f} ms,"
            f" lerobot {values['lerobot_median_s'] * 1e3:.0f} ms, speedup {values['speedup']:.3f}"
            f" (torch {torch.__version__}, one process)"
        )
    if args.out:
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
