"""Drive ``dcvla serve`` with openpi-client's ``WebsocketClientPolicy``, unchanged (run in its own venv).

Usage: ``python openpi_client_check.py HOST PORT [--api-key KEY] [--expect-refused]``. Uses only
openpi-client (and the websockets and numpy it brings; it pins numpy<2, so this runs outside the dcvla
environment). Prints a JSON report; exits 1 if a check fails. ``--api-key`` is passed to
``WebsocketClientPolicy(api_key=...)``; with ``--expect-refused`` the script only checks that the server
refuses the handshake and reports the HTTP status.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from openpi_client.websocket_client_policy import WebsocketClientPolicy
from websockets.exceptions import InvalidStatus


def refused(host: str, port: int, api_key: str | None) -> int:
    """Connect expecting the handshake to be refused; prints ``{"status": code, "body": text}``."""
    try:
        WebsocketClientPolicy(host, port, api_key=api_key)
    except InvalidStatus as exc:
        body = exc.response.body.decode("utf-8", "replace")
        print(json.dumps({"status": exc.response.status_code, "body": body}))
        return 0
    print(json.dumps({"status": None, "body": "the server accepted the connection"}))
    return 1


def main(host: str, port: int, api_key: str | None = None) -> int:
    policy = WebsocketClientPolicy(host, port, api_key=api_key)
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
    parser = argparse.ArgumentParser()
    parser.add_argument("host")
    parser.add_argument("port", type=int)
    parser.add_argument("--api-key")
    parser.add_argument("--expect-refused", action="store_true")
    args = parser.parse_args()
    check = refused if args.expect_refused else main
    sys.exit(check(args.host, args.port, args.api_key))
