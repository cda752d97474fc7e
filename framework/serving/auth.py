"""Who may connect to ``dcvla serve``: an API key in openpi-client's own header, checked at the handshake.

openpi-client's ``WebsocketClientPolicy(host, port, api_key=KEY)`` opens its websocket with the header
``Authorization: Api-Key KEY``; :class:`framework.serving.client.PolicyClient` sends the same. A server
started with a key answers a websocket handshake without that header 401 (Unauthorized) and one with
another key 403 (Forbidden), before the connection opens, so a refused client never gets the metadata
or sends a message. Keys are compared in constant time (``hmac.compare_digest``) and never logged.

Binding an address other than loopback without a key exposes the policy to every network the machine
is on; the command line refuses it unless ``--insecure`` says so (:func:`check_exposure`).
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import os
import socket
from http import HTTPStatus

from framework.core.errors import InvalidInputError

API_KEY_ENV = "DCVLA_API_KEY"  # environment variable read when --api-key is not given
AUTH_HEADER = "Authorization"  # the header openpi-client sends its api_key in
AUTH_SCHEME = "Api-Key"  # the scheme of that header: "Authorization: Api-Key <key>"


def resolve_api_key(flag: str | None, environ: dict[str, str] | None = None) -> str | None:
    """The server's key: ``--api-key`` if given, else ``DCVLA_API_KEY`` if set and non-empty, else None.

    Args:
        flag: The value of ``--api-key`` (None: not given).
        environ: The environment (None: ``os.environ``).

    Returns:
        The key, or None for a server without one.

    Raises:
        InvalidInputError: The key is empty or holds characters other than visible ASCII (it travels in
            an HTTP header, where spaces at its ends and control characters do not survive).
    """
    env = os.environ if environ is None else environ
    source, key = ("--api-key", flag) if flag is not None else (API_KEY_ENV, env.get(API_KEY_ENV) or None)
    if key is None:
        return None
    if not key or not all("!" <= c <= "~" for c in key):
        raise InvalidInputError(
            f"{source}: expected a non-empty key of visible ASCII characters (no spaces), "
            f"got {len(key)} character(s) that are not"
        )
    return key


def is_loopback(host: str) -> bool:
    """Whether binding ``host`` reaches this machine only (every address it resolves to is loopback).

    ``""``, ``0.0.0.0`` and ``::`` (every interface), other addresses and names that do not resolve are
    not loopback.
    """
    if not host:
        return False
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except (OSError, UnicodeError):
        return False
    addresses = {info[4][0].split("%", 1)[0] for info in infos}
    return bool(addresses) and all(ipaddress.ip_address(a).is_loopback for a in addresses)


def check_exposure(host: str, api_key: str | None, insecure: bool) -> None:
    """Refuse to serve a non-loopback ``host`` without a key unless ``insecure``.

    Raises:
        InvalidInputError: ``host`` is reachable from other machines, no key was given and
            ``insecure`` is False.
    """
    if api_key is None and not insecure and not is_loopback(host):
        raise InvalidInputError(
            f"--host {host or repr(host)}: binding an address other than loopback exposes the policy to "
            f"every network this machine is on; give a key with --api-key KEY (or {API_KEY_ENV}), "
            "which clients send as 'Authorization: Api-Key KEY', or pass --insecure to serve without one"
        )


def refusal(authorization: list[str], api_key: str) -> tuple[HTTPStatus, str] | None:
    """Why a handshake with these ``Authorization`` header values is refused, or None to accept it.

    Args:
        authorization: Every ``Authorization`` header value of the request (normally none or one).
        api_key: The server's key.

    Returns:
        None for exactly one ``Api-Key`` header (scheme case-insensitive) holding the key; else
        ``(401, reason)`` when no usable header was sent (none, several, another scheme, an empty key)
        and ``(403, reason)`` for a wrong key.
    """
    expected = f"expected the header '{AUTH_HEADER}: {AUTH_SCHEME} <key>'"
    if not authorization:
        return HTTPStatus.UNAUTHORIZED, f"this server needs an API key: {expected}"
    if len(authorization) > 1:
        return HTTPStatus.UNAUTHORIZED, f"{len(authorization)} {AUTH_HEADER} headers: {expected} once"
    scheme, _, sent = authorization[0].strip().partition(" ")
    if scheme.lower() != AUTH_SCHEME.lower():
        return HTTPStatus.UNAUTHORIZED, f"{AUTH_HEADER} scheme is not {AUTH_SCHEME}: {expected}"
    if not sent.strip():
        return HTTPStatus.UNAUTHORIZED, f"empty API key: {expected}"
    if not hmac.compare_digest(sent.strip().encode(), api_key.encode()):
        return HTTPStatus.FORBIDDEN, "wrong API key"
    return None


class RedactAuthorization(logging.Filter):
    """Blanks the ``Authorization`` value in websockets' debug log of request headers (``dcvla -v``).

    websockets logs each header of a handshake as ``"< %s: %s"`` at DEBUG; this keeps the header's name
    and replaces its value, so the key never reaches a log.
    """

    def filter(self, record: logging.LogRecord) -> bool:
        """Keep every record; rewrite the arguments of an ``Authorization`` header line."""
        args = record.args
        if isinstance(args, tuple) and len(args) == 2 and str(args[0]).lower() == AUTH_HEADER.lower():
            record.args = (args[0], "[redacted]")
        return True


def redacting_logger(name: str = "websockets.server") -> logging.Logger:
    """The logger ``name`` with one :class:`RedactAuthorization` filter on it (added once)."""
    logger = logging.getLogger(name)
    if not any(isinstance(f, RedactAuthorization) for f in logger.filters):
        logger.addFilter(RedactAuthorization())
    return logger
