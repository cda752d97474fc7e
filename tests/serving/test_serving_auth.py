"""``dcvla serve --api-key``: the handshake check, the key's source, and the non-loopback guard."""

from __future__ import annotations

import logging
import urllib.request
from http import HTTPStatus
from pathlib import Path

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from framework.cli import main
from framework.core.errors import InvalidInputError
from framework.serving import auth
from framework.serving.auth import check_exposure, is_loopback, refusal, resolve_api_key
from framework.serving.client import PolicyClient
from framework.serving.server import PolicyServer, ServerThread
from framework.serving.spec import ServingSpec

KEY = "s3cret-K3y_0123"


@pytest.mark.parametrize(
    ("headers", "status"),
    [
        (["Api-Key s3cret-K3y_0123"], None),  # openpi-client's f"Api-Key {api_key}"
        (["api-key s3cret-K3y_0123"], None),  # auth schemes are case-insensitive (RFC 9110 11.1)
        ([], HTTPStatus.UNAUTHORIZED),
        (["Bearer s3cret-K3y_0123"], HTTPStatus.UNAUTHORIZED),
        (["Api-Key"], HTTPStatus.UNAUTHORIZED),
        (["Api-Key s3cret-K3y_0123", "Api-Key s3cret-K3y_0123"], HTTPStatus.UNAUTHORIZED),
        (["Api-Key s3cret-K3y_012"], HTTPStatus.FORBIDDEN),  # a prefix of the key
        (["Api-Key s3cret-K3y_01234"], HTTPStatus.FORBIDDEN),  # the key plus one character
        (["Api-Key S3CRET-K3Y_0123"], HTTPStatus.FORBIDDEN),  # keys are case-sensitive
    ],
)
def test_refusal_of_authorization_headers(headers: list[str], status: HTTPStatus | None) -> None:
    refused = refusal(headers, KEY)
    assert (refused and refused[0]) == status
    if refused is not None:
        assert KEY not in refused[1]


def test_the_key_is_compared_in_constant_time(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[bytes, bytes]] = []

    def spy(a: bytes, b: bytes) -> bool:
        calls.append((a, b))
        return a == b

    monkeypatch.setattr(auth.hmac, "compare_digest", spy)
    assert refusal([f"Api-Key {KEY}"], KEY) is None
    assert calls == [(KEY.encode(), KEY.encode())]


def test_api_key_option_wins_over_the_environment() -> None:
    env = {"DCVLA_API_KEY": "from-env"}
    assert resolve_api_key("from-flag", env) == "from-flag"
    assert resolve_api_key(None, env) == "from-env"
    assert resolve_api_key(None, {}) is None
    assert resolve_api_key(None, {"DCVLA_API_KEY": ""}) is None  # `DCVLA_API_KEY= dcvla serve`: unset
    with pytest.raises(InvalidInputError, match="--api-key: expected a non-empty key"):
        resolve_api_key("", env)
    with pytest.raises(InvalidInputError, match="DCVLA_API_KEY: expected a non-empty key") as info:
        resolve_api_key(None, {"DCVLA_API_KEY": "two words"})
    assert "two words" not in str(info.value)


@pytest.mark.parametrize(
    ("host", "loopback"),
    [
        ("127.0.0.1", True),
        ("127.1.2.3", True),
        ("::1", True),
        ("localhost", True),
        ("0.0.0.0", False),
        ("::", False),
        ("", False),
        ("192.0.2.7", False),  # TEST-NET-1 (RFC 5737)
        ("no-such-host.invalid", False),  # .invalid never resolves (RFC 2606)
    ],
)
def test_is_loopback(host: str, loopback: bool) -> None:
    assert is_loopback(host) is loopback


def test_check_exposure() -> None:
    check_exposure("127.0.0.1", None, insecure=False)
    check_exposure("0.0.0.0", KEY, insecure=False)
    check_exposure("0.0.0.0", None, insecure=True)
    with pytest.raises(InvalidInputError, match="--api-key") as info:
        check_exposure("0.0.0.0", None, insecure=False)
    assert "--insecure" in str(info.value) and "--host 0.0.0.0" in str(info.value)


def test_serve_on_every_interface_without_a_key_exits_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    monkeypatch.delenv("DCVLA_API_KEY", raising=False)
    missing = str(tmp_path / "no_run")
    assert main(["serve", missing, "--host", "0.0.0.0"]) == 2
    err = capsys.readouterr().err
    assert "--api-key" in err and "--insecure" in err and "--host 0.0.0.0" in err
    # --insecure, or a key from either source, get past the guard (to the missing checkpoint)
    for extra, env in ((["--insecure"], None), (["--api-key", KEY], None), ([], KEY)):
        if env is not None:
            monkeypatch.setenv("DCVLA_API_KEY", env)
        assert main(["serve", missing, "--host", "0.0.0.0", *extra]) == 2
        err = capsys.readouterr().err
        assert "--insecure" not in err and missing in err and KEY not in err


RAW_CLIENT = "raw-client"  # logger of the handshakes made without PolicyClient (it logs what it sends)


def _status(url: str, headers: dict[str, str] | None) -> int:
    """The HTTP status a websocket handshake with ``headers`` is answered with (101: accepted)."""
    try:
        with connect(url, additional_headers=headers, open_timeout=30, logger=logging.getLogger(RAW_CLIENT)):
            return 101
    except InvalidStatus as exc:
        return exc.response.status_code


SPEC = ServingSpec(
    run="keyed",
    method="no_demo",
    checkpoint="/nowhere/step_00000001",
    step=1,
    action_horizon=16,
    action_dim=7,
    state_dim=8,
    cameras=("observation.images.front",),
    image_size=(32, 32),
    demo_mode="none",
    demo_num_frames=None,
    demo_image_size=None,
)


def test_server_refuses_handshakes_without_the_key(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)  # as `dcvla -v serve` logs: websockets' header lines too
    # (and on websockets' own logger: `dcvla serve` without -v, run by a test before, set it to WARNING)
    caplog.set_level(logging.DEBUG, logger="websockets")
    # no policy: handshakes are decided and the metadata sent before any request could reach one
    server = PolicyServer(None, SPEC, api_key=KEY)  # type: ignore[arg-type]
    with ServerThread(server) as thread:
        assert _status(thread.url, None) == 401
        assert _status(thread.url, {"Authorization": "Api-Key wrong"}) == 403
        assert _status(thread.url, {"Authorization": f"Bearer {KEY}"}) == 401
        assert server.refused == 3 and server.connections == 0  # refused before the handler ran
        with urllib.request.urlopen(f"http://127.0.0.1:{thread.port}/healthz", timeout=10) as reply:
            assert reply.status == 200  # the health check needs no key
        with PolicyClient(thread.url, api_key=KEY) as client:  # its own debug log blanks the key too
            assert client.metadata["run"] == "keyed" and client.metadata["action_horizon"] == 16
        with pytest.raises(InvalidStatus):
            PolicyClient(thread.url)
    lines = [(r.name, r.getMessage()) for r in caplog.records]
    assert ("websockets.server", "< Authorization: [redacted]") in lines  # the header's debug line
    assert ("websockets.client", "> Authorization: [redacted]") in lines
    assert any(name == "framework.serving.server" and "HTTP 403" in line for name, line in lines)
    assert [(name, line) for name, line in lines if KEY in line and name != RAW_CLIENT] == []
