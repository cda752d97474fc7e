"""A small synchronous client of ``dcvla serve`` for users without ``openpi-client``.

Example::

    from framework.serving.client import PolicyClient

    with PolicyClient("127.0.0.1", 8000) as client:
        print(client.metadata["action_horizon"], client.metadata["cameras"])
        client.reset("put the red block in the bowl", demo=video)  # video: (T, H, W, 3) uint8
        while not done:
            reply = client.step({"front": image}, state, executed=8)  # image: (H, W, 3) uint8
            actions = reply["actions"]  # (H, A) float32; execute the first 8

It needs only ``websockets`` and ``msgpack`` (and numpy); the wire format is openpi's, so the two
clients are interchangeable.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from websockets.sync.client import ClientConnection, connect

from framework.serving.auth import AUTH_HEADER, AUTH_SCHEME, redacting_logger
from framework.serving.codec import packb, unpackb


class ServerError(RuntimeError):
    """The server answered a request with an error message (the connection stays usable)."""


class PolicyClient:
    """One connection to a policy server (one episode at a time).

    Args:
        host: Host name, or a full ``ws://host:port`` URL (then ``port`` is ignored).
        port: TCP port.
        open_timeout_s: How long to wait for the connection and the metadata.
        timeout_s: How long to wait for each reply (None: forever).
        api_key: Key of a server started with ``--api-key``, sent as ``Authorization: Api-Key <key>``
            (as openpi-client sends it; None: no header).

    Attributes:
        metadata: What the server sent on connect (action horizon, cameras, demo needs, ...).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int | None = 8000,
        open_timeout_s: float = 30,
        timeout_s: float | None = None,
        api_key: str | None = None,
    ) -> None:
        self.url = host if host.startswith(("ws://", "wss://")) else f"ws://{host}:{port}"
        self.timeout_s = timeout_s
        # entered by hand: websockets >= 17 wants connect() used as a context manager (as the with-block
        # of this class does); before 17, connect() returns the connection itself, which enters as itself
        headers = None if api_key is None else {AUTH_HEADER: f"{AUTH_SCHEME} {api_key}"}
        opened = connect(
            self.url,
            compression=None,
            max_size=None,
            open_timeout=open_timeout_s,
            additional_headers=headers,
            logger=redacting_logger("websockets.client"),  # its debug log of headers: no key
        )
        self._ws: ClientConnection = opened.__enter__()
        self.metadata: dict[str, Any] = unpackb(self._ws.recv(timeout=open_timeout_s))

    def send_raw(self, message: bytes | str) -> bytes | str:
        """Send one raw message and return the raw reply (bytes, or an error string)."""
        self._ws.send(message)
        return self._ws.recv(timeout=self.timeout_s)

    def request(self, message: dict[str, Any]) -> dict[str, Any]:
        """Send one request dict and return the reply dict.

        Raises:
            ServerError: The server rejected the request (its message says why).
        """
        reply = self.send_raw(packb(message))
        if isinstance(reply, str):
            raise ServerError(reply)
        return unpackb(reply)

    def reset(
        self,
        prompt: str,
        demo: np.ndarray | None = None,
        episode_length: int | None = None,
        seed: int | None = None,
        images: dict[str, np.ndarray] | None = None,
        state: np.ndarray | None = None,
        executed: int | None = None,
        task: str | None = None,
    ) -> dict[str, Any]:
        """Start an episode; with ``images`` and ``state`` the reply also holds the first chunk.

        Args:
            prompt: The instruction.
            demo: ``(T, H, W, 3)`` uint8 demonstration (needed when ``metadata["needs_demo"]``), or
                ``{camera key: video}``: the server keeps the task's demo view (``metadata["demo_cameras"]``,
                else ``metadata["demo_camera"]``).
            episode_length: Expected episode length in steps.
            seed: Seed of the episode's sampling noise.
            images: Camera name -> ``(H, W, 3)`` uint8 of the first observation.
            state: ``(S,)`` float state of the first observation.
            executed: Actions of the first chunk executed before the next request (None: H).
            task: The task name (with ``prompt``, it picks the view of a multi-view demo).

        Returns:
            ``{"reset": True, "episode", "step", ...}`` plus ``"actions"`` ``(H, A)`` when an observation
            was sent.
        """
        message: dict[str, Any] = {"reset": True, "prompt": prompt}
        optional = {"demo": demo, "episode_length": episode_length, "seed": seed, "task": task}
        optional.update({"images": images, "state": state, "executed": executed})
        message.update({k: v for k, v in optional.items() if v is not None})
        return self.request(message)

    def step(
        self, images: dict[str, np.ndarray], state: np.ndarray, executed: int | None = None
    ) -> dict[str, Any]:
        """Plan one chunk for the current observation.

        Args:
            images: Camera name -> ``(H, W, 3)`` uint8 (every camera of ``metadata["cameras"]``).
            state: ``(S,)`` float raw state.
            executed: Actions of this chunk executed before the next request (None: H).

        Returns:
            ``{"actions": (H, A) float32, "step": t, "server_timing": {...}}``.
        """
        message: dict[str, Any] = {"images": images, "state": state}
        if executed is not None:
            message["executed"] = executed
        return self.request(message)

    def close(self) -> None:
        """Close the connection."""
        self._ws.close()

    def __enter__(self) -> PolicyClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
