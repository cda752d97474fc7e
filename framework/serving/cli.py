"""``dcvla serve CHECKPOINT``: the policy server's command line."""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import signal
from pathlib import Path

from framework.core.cli import SubParsers, add_command
from framework.core.errors import InvalidInputError


def _cmd_serve(args: argparse.Namespace) -> int:
    from framework.serving.auth import API_KEY_ENV, check_exposure, resolve_api_key
    from framework.serving.load import load_policy
    from framework.serving.model_thread import ModelThread
    from framework.serving.server import PolicyServer

    if args.max_batch < 1:
        raise InvalidInputError(f"--max-batch must be >= 1, got {args.max_batch}")
    if args.batch_timeout_ms < 0:
        raise InvalidInputError(f"--batch-timeout-ms must be >= 0, got {args.batch_timeout_ms}")
    if not 0 <= args.port <= 65535:
        raise InvalidInputError(f"--port must be in [0, 65535], got {args.port}")
    api_key = resolve_api_key(args.api_key)
    check_exposure(args.host, api_key, args.insecure)  # before the (slow) policy load
    if not args.verbose:  # websockets logs every connection and health check at INFO
        logging.getLogger("websockets").setLevel(logging.WARNING)
    model_thread = ModelThread()  # loads and runs the policy: the only thread of this process in torch
    checkpoint = Path(args.checkpoint)
    policy, spec = model_thread.run(
        load_policy, checkpoint, args.device, args.seed, args.max_batch, args.weights_dtype
    )
    server = PolicyServer(
        policy,
        spec,
        args.max_batch,
        args.batch_timeout_ms,
        args.max_message_mb,
        model_thread=model_thread,
        api_key=api_key,
    )
    if api_key is None:
        access = "no API key: anyone who reaches the port may use the policy"
    else:
        source = "--api-key" if args.api_key is not None else API_KEY_ENV
        access = f"API key from {source}: clients must send 'Authorization: Api-Key <key>'"

    def ready(host: str, port: int) -> None:
        print(f"serving {spec.run} ({spec.method}, step {spec.step}) on ws://{host}:{port}", flush=True)
        print(access, flush=True)
        print(json.dumps(spec.metadata(), indent=2), flush=True)

    async def main() -> None:
        stop = asyncio.get_running_loop().create_future()
        for sig in (signal.SIGINT, signal.SIGTERM):
            asyncio.get_running_loop().add_signal_handler(sig, lambda: stop.done() or stop.set_result(None))
        await server.serve(args.host, args.port, ready=ready, stop=stop)

    try:
        asyncio.run(main())
    except OSError as exc:  # e.g. the port is taken
        raise InvalidInputError(f"cannot listen on {args.host}:{args.port}: {exc.strerror or exc}") from exc
    finally:
        model_thread.shutdown()
    print("server stopped", flush=True)
    return 0


def add_serve_command(parent: SubParsers) -> None:
    """``dcvla serve CHECKPOINT [--host] [--port] [--api-key] ...``."""
    from framework.serving.auth import API_KEY_ENV
    from framework.serving.spec import DEFAULT_MAX_MESSAGE_MB, DEFAULT_PORT

    p = add_command(
        parent,
        "serve",
        help="serve a trained policy over openpi's websocket protocol (RoboCasa, real robots)",
        description="Serve a trained policy over openpi's websocket protocol (msgpack + numpy); "
        "openpi-client's WebsocketClientPolicy and framework.serving.client.PolicyClient drive it. "
        "See docs/serving.md for the requests and replies.",
    )
    p.add_argument(
        "checkpoint", help="run directory (its latest checkpoint) or RUN/checkpoints/step_XXXXXXXX"
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to bind (default 127.0.0.1: this machine only; 0.0.0.0: every network this "
        "machine is on, which needs --api-key or --insecure)",
    )
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT})")
    p.add_argument("--device", help="torch device (default: cuda when available, else cpu)")
    p.add_argument("--seed", type=int, default=0, help="base noise seed of episodes reset without a seed")
    p.add_argument("--max-batch", type=int, default=8, help="most step requests per forward pass")
    p.add_argument(
        "--batch-timeout-ms",
        type=float,
        default=5.0,
        help="longest wait for more step requests once one is pending (default 5)",
    )
    p.add_argument(
        "--max-message-mb",
        type=float,
        default=DEFAULT_MAX_MESSAGE_MB,
        help=f"largest accepted message, e.g. a demo video (default {DEFAULT_MAX_MESSAGE_MB})",
    )
    p.add_argument(
        "--weights-dtype",
        choices=["fp32", "bf16", "fp16"],
        default="fp32",
        help="dtype of the served weights (default fp32, as trained; bf16 as GR00T N1.5 is deployed on GPUs)",
    )
    p.add_argument(
        "--api-key",
        metavar="KEY",
        help="accept only websocket handshakes with the header 'Authorization: Api-Key KEY' (what "
        "openpi-client's WebsocketClientPolicy(api_key=KEY) sends); others get HTTP 401/403 before any "
        f"message. Default: the environment variable {API_KEY_ENV}; this option wins over it. The "
        "variable keeps the key out of the process list",
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="allow a --host other than loopback without an API key (anyone on the network may connect)",
    )
    p.set_defaults(func=_cmd_serve)
