"""The client side of ``dcvla bench serve``: openpi-client's ``WebsocketClientPolicy`` timing step requests.

Runs in the openpi-client venv (:mod:`framework.serving.openpi_env`; numpy<2), so it imports nothing of
dcvla. Usage::

    python openpi_client_loop.py HOST PORT REQUEST.npz

``REQUEST.npz`` holds the observation every step sends and the episode's reset: ``prompt`` (str),
``cameras`` (V,) str, ``images`` ``(V, H, W, 3)`` uint8, ``state`` ``(S,)`` float32, and for methods with a
demo ``demo`` ``(T, h, w, 3)`` uint8 (plus ``episode_length`` when the method reads it).

The client connects, resets one episode and prints one JSON line ``{"ready": true, "numpy": ...,
"metadata": {...}}``. Then each line read from stdin is a command: ``N`` sends N step requests back to back
(``executed`` 0, so every chunk is planned for step 0, as the in-process calls are) and prints one JSON
line::

    {"times_s": [N round trips, s], "server_ms": [N server total_ms], "batch_sizes": [N],
     "shapes": [distinct action shapes], "dtypes": [distinct action dtypes], "finite": bool}

``quit`` or the end of stdin ends it. A failed request prints ``{"error": "..."}`` and exits 1.
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

import numpy as np
from openpi_client.websocket_client_policy import WebsocketClientPolicy


def _load(path: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(reset request, step request)`` from ``REQUEST.npz``."""
    with np.load(path) as data:
        arrays = {key: data[key] for key in data.files}
    images = {str(name): image for name, image in zip(arrays["cameras"], arrays["images"], strict=True)}
    step = {"images": images, "state": arrays["state"], "executed": 0}
    reset: dict[str, Any] = {"reset": True, "prompt": str(arrays["prompt"]), "seed": 0}
    if "demo" in arrays:
        reset["demo"] = arrays["demo"]
    if "episode_length" in arrays:
        reset["episode_length"] = int(arrays["episode_length"])
    return reset, step


def _steps(policy: WebsocketClientPolicy, step: dict[str, Any], n: int) -> dict[str, Any]:
    """``n`` timed step requests; their round trips, server timings and what the actions looked like."""
    times, server_ms, batch_sizes, shapes, dtypes, finite = [], [], [], set(), set(), True
    for _ in range(n):
        start = time.perf_counter()
        reply = policy.infer(step)
        times.append(time.perf_counter() - start)
        actions = reply["actions"]
        shapes.add(tuple(int(d) for d in actions.shape))
        dtypes.add(str(actions.dtype))
        finite = finite and bool(np.isfinite(actions).all())
        server_ms.append(float(reply["server_timing"]["total_ms"]))
        batch_sizes.append(int(reply["server_timing"]["batch_size"]))
    return {
        "times_s": times,
        "server_ms": server_ms,
        "batch_sizes": batch_sizes,
        "shapes": sorted(list(s) for s in shapes),
        "dtypes": sorted(dtypes),
        "finite": finite,
    }


def _say(message: dict[str, Any]) -> None:
    print(json.dumps(message), flush=True)


def main(host: str, port: int, request_path: str) -> int:
    """Connect, reset, then answer stdin commands (see the module docstring); returns the exit code."""
    reset, step = _load(request_path)
    try:
        policy = WebsocketClientPolicy(host, port)
        policy.infer(reset)
        _say({"ready": True, "numpy": np.__version__, "metadata": policy.get_server_metadata()})
        for line in sys.stdin:
            command = line.strip()
            if command == "quit":
                break
            _say(_steps(policy, step, int(command)))
    except Exception as exc:  # reported to the bench, which raises it with this process's stderr
        _say({"error": f"{type(exc).__name__}: {exc}"})
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], int(sys.argv[2]), sys.argv[3]))
