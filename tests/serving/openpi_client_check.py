"""Drive ``dcvla serve`` with openpi-client's ``WebsocketClientPolicy``, unchanged (run in its own venv).

Usage: ``python openpi_client_check.py HOST PORT``. Uses only openpi-client and numpy (openpi-client pins
numpy<2, so this runs outside the dcvla environment). Prints a JSON report; exits 1 if a check fails.
"""

from __future__ import annotations

import json
import sys

import numpy as np
from openpi_client.websocket_client_policy import WebsocketClientPolicy


def main(host: str, port: int) -> int:
    policy = WebsocketClientPolicy(host, port)
    meta = policy.get_server_metadata()
    rng = np.random.default_rng(0)
    h, w = meta["image_size"]
    horizon, action_dim = meta["action_horizon"], meta["action_dim"]
    images = {
        name.rsplit(".", 1)[-1]: rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for name in meta["cameras"]
    }
    state = rng.standard_normal(meta["state_dim"]).astype(np.float32)
    demo = rng.integers(0, 256, (12, h, w, 3), dtype=np.uint8)
    report: dict = {"metadata": meta, "numpy": np.__version__}

    reset = policy.infer({"reset": True, "prompt": "pick the red block", "demo": demo, "seed": 0})
    report["reset"] = {k: v for k, v in reset.items() if k != "server_timing"}
    first = policy.infer({"images": images, "state": state, "executed": 8})
    report["first"] = {"shape": list(first["actions"].shape), "dtype": str(first["actions"].dtype)}
    report["first"]["step"] = int(first["step"])
    try:
        policy.infer({"images": images, "state": state[:2]})
        report["error"] = None
    except RuntimeError as exc:
        report["error"] = str(exc)
    second = policy.infer({"images": images, "state": state})
    report["second"] = {"shape": list(second["actions"].shape), "step": int(second["step"])}
    report["server_timing"] = second["server_timing"]
    print(json.dumps(report, default=str))

    ok = (
        reset.get("reset") is True
        and first["actions"].shape == (horizon, action_dim)
        and first["actions"].dtype == np.float32
        and int(first["step"]) == 0
        and report["error"] is not None
        and "invalid request: state" in report["error"]
        and second["actions"].shape == (horizon, action_dim)
        and int(second["step"]) == 8
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], int(sys.argv[2])))
