"""The browser sockets' rules without a server: whose Origin is this server's own, each socket's
message bounds (two token buckets, on a hand-driven clock) and the order of the handshake's checks.
The real server refusing is in test_web_core.py's process test (one web service, no browser)."""

from __future__ import annotations

import msgspec
import pytest

from protocol.codec import MAX_PAYLOAD, BadPayload
from protocol.messages import MAX_NOTE, MIC_RATE
from services.web.core import (
    AVATAR_LIMITS,
    CONSOLE_LIMITS,
    MessageGuard,
    ServedAt,
    SocketLimits,
    SocketOverrun,
    origin_refusal,
    socket_refusal,
)
from services.web.settings import WebSettings

LOOPBACK = ServedAt("127.0.0.1", 8080)
EVERYWHERE = ServedAt("0.0.0.0", 8080, names=("robot", "robot.local"))
PROXIED = ServedAt("127.0.0.1", 8080, origins=("https://robot.example.org",))


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@pytest.mark.parametrize(
    ("served", "origin", "scheme", "host", "allowed"),
    [
        (LOOPBACK, None, "ws", "127.0.0.1:8080", True),  # no Origin: not a browser, the token decides
        (LOOPBACK, "http://127.0.0.1:8080", "ws", "127.0.0.1:8080", True),
        (LOOPBACK, "http://localhost:8080", "ws", "localhost:8080", True),
        (LOOPBACK, "http://[::1]:8080", "ws", "[::1]:8080", True),
        (LOOPBACK, "HTTP://LOCALHOST:8080", "ws", "localhost:8080", True),  # a scheme and a host have no case
        (LOOPBACK, "https://127.0.0.1:8080", "ws", "127.0.0.1:8080", False),  # served as http, not https
        (LOOPBACK, "http://127.0.0.1:8081", "ws", "127.0.0.1:8080", False),  # another port: another site
        (LOOPBACK, "http://127.0.0.1", "ws", "127.0.0.1:8080", False),  # port 80
        (LOOPBACK, "http://evil.example:8080", "ws", "127.0.0.1:8080", False),
        (LOOPBACK, "http://evil.example:8080", "ws", "evil.example:8080", False),  # DNS rebinding
        (LOOPBACK, "null", "ws", "127.0.0.1:8080", False),  # a sandboxed frame, a file
        (LOOPBACK, "http://127.0.0.1:8080/page", "ws", "127.0.0.1:8080", False),
        (ServedAt("127.0.0.1", 8443), "https://127.0.0.1:8443", "wss", "127.0.0.1:8443", True),
        (ServedAt("192.168.1.5", 8080), "http://192.168.1.5:8080", "ws", "192.168.1.5:8080", True),
        (ServedAt("192.168.1.5", 8080), "http://localhost:8080", "ws", "localhost:8080", False),
        (EVERYWHERE, "http://192.168.1.5:8080", "ws", "192.168.1.5:8080", True),  # the address it was asked at
        (EVERYWHERE, "http://robot.local:8080", "ws", "robot.local:8080", True),  # the machine's own name
        (EVERYWHERE, "http://localhost:8080", "ws", "localhost:8080", True),
        (EVERYWHERE, "http://192.168.1.9:8080", "ws", "192.168.1.5:8080", False),  # another machine's page
        (EVERYWHERE, "http://rebound.example:8080", "ws", "rebound.example:8080", False),  # DNS rebinding
        (EVERYWHERE, "http://192.168.1.5:8080", "ws", None, False),
        (PROXIED, "https://robot.example.org", "ws", "127.0.0.1:8080", True),  # web.origins, as given
        (PROXIED, "https://robot.example.org:443", "ws", "127.0.0.1:8080", True),  # its default port
        (PROXIED, "http://robot.example.org", "ws", "127.0.0.1:8080", False),
        (PROXIED, "http://127.0.0.1:8080", "ws", "127.0.0.1:8080", True),  # still its own address too
    ],
)
def test_a_socket_is_opened_by_a_page_of_this_servers_own_address_only(served, origin, scheme, host, allowed) -> None:
    assert (origin_refusal(origin, scheme, host, served) is None) is allowed


def test_an_origin_refused_is_named_shortened_and_so_is_the_address_it_is_not() -> None:
    assert origin_refusal("http://evil.example:8080", "ws", "127.0.0.1:8080", LOOPBACK) == (
        "Origin 'http://evil.example:8080' is not this server's (http://127.0.0.1:8080): a page of another site"
    )
    assert origin_refusal("http://10.0.0.1:8080", "ws", "10.0.0.2:8080", EVERYWHERE) == (
        "Origin 'http://10.0.0.1:8080' is not this server's (http://<this machine>:8080): a page of another site"
    )
    assert origin_refusal("null", "ws", None, LOOPBACK) == "Origin 'null' is not a page's address"
    assert origin_refusal("x" * 500, "ws", None, LOOPBACK) == f"Origin {'x' * 100!r} is not a page's address"


def outcome(guard: MessageGuard, size: int = 10) -> str:
    try:
        guard.admit(size)
    except SocketOverrun:
        return "close"
    except BadPayload:
        return "drop"
    return "ok"


TEST_LIMITS = SocketLimits("test", most_open=1, max_message=100, rate=2, burst=3)


def test_messages_over_the_rate_are_dropped_and_a_socket_far_over_it_is_closed() -> None:
    clock = Clock()
    guard = MessageGuard(TEST_LIMITS, clock)
    # 8 a second against 2 a second in bursts of 3, a message every 1/8 s: the messages' bucket, given
    # 0.25 a tick, holds 3 -> 2, 2.25 -> 1.25, 1.5 -> 0.5, 0.75 (drop), 1.0 -> 0, 0.25, 0.5, 0.75
    # (drops), 1.0 -> 0, 0.25 (drop). The slack, refilled for the time since its last drop: 3 -> 2 at
    # 0.375 s, 2.5 -> 1.5, 1.75 -> 0.75, 1.0 -> 0 at 0.875 s, and 0.5 at 1.125 s: less than one, closed
    seen = []
    for tick in range(10):
        clock.now = tick / 8
        seen.append(outcome(guard))
    assert seen == ["ok", "ok", "ok", "drop", "ok", "drop", "drop", "drop", "ok", "close"]


def test_a_socket_at_twice_its_rate_loses_half_its_messages_and_stays_open() -> None:
    clock = Clock()
    guard = MessageGuard(TEST_LIMITS, clock)
    seen = []
    for tick in range(400):  # 4 a second for 100 s: every drop is given back to the slack before the next
        clock.now = tick / 4
        seen.append(outcome(guard))
    # admitted by tick 399: the burst of 3 and 2 a second for 99.75 s, floor(3 + 199.5) = 202
    assert (seen.count("ok"), seen.count("drop"), seen.count("close")) == (202, 198, 0)


def test_a_message_over_the_sockets_size_is_dropped_and_still_costs_its_place() -> None:
    clock = Clock()
    guard = MessageGuard(TEST_LIMITS, clock)
    with pytest.raises(BadPayload, match=r"^a message of 101 bytes is over the test socket's 100-byte limit$"):
        guard.admit(101)
    assert [outcome(guard, 100), outcome(guard, 100), outcome(guard, 100)] == ["ok", "ok", "drop"]


@pytest.mark.parametrize(
    ("origin", "token", "open_now", "refused"),
    [
        ("http://127.0.0.1:8080", "s3cret", 0, None),
        (None, "s3cret", 1, None),  # a program with the token
        ("http://127.0.0.1:8080", "s3cret", 2, (503, "2 test sockets are open already, 2 at most")),
        ("http://127.0.0.1:8080", "wrong", 2, (403, "the test socket needs its token: a wrong or missing one")),
        (None, None, 0, (403, "the test socket needs its token: a wrong or missing one")),
        # a foreign page is refused whatever its token; it is not told whether the token was right
        ("http://evil.example", "s3cret", 0, (403, "Origin 'http://evil.example' is not this server's")),
        ("http://evil.example", "wrong", 0, (403, "Origin 'http://evil.example' is not this server's")),
    ],
)
def test_a_handshake_is_checked_for_its_origin_then_its_token_then_the_sockets_open(
    origin, token, open_now, refused
) -> None:
    limits = SocketLimits("test", most_open=2, max_message=100, rate=1, burst=1)
    got = socket_refusal(limits, token, "s3cret", origin, "ws", "127.0.0.1:8080", LOOPBACK, open_now)
    if refused is None:
        assert got is None
    else:
        assert got is not None and got[0] == refused[0] and got[1].startswith(refused[1])
        assert "s3cret" not in got[1]


def test_the_sockets_bounds_fit_what_the_pages_send() -> None:
    # the fastest avatar page: 30 frames a second (web.fps at most), 10 sound chunks of 0.1 s, a done report or two
    fastest = 30 + MIC_RATE // 1600 + 2
    assert fastest == 42 < AVATAR_LIMITS.rate and AVATAR_LIMITS.max_message == MAX_PAYLOAD == 65536
    with pytest.raises(msgspec.ValidationError, match="Expected `float` <= 30.0"):
        msgspec.convert({"fps": 31}, WebSettings)
    # a console's marker: a note of 1000 characters, each escaped as \uXXXX, and 1 KiB for the rest
    assert CONSOLE_LIMITS.max_message == 6 * MAX_NOTE + 1024 == 7024
