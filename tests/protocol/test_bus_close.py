"""A session's close is not held up by a peer that does not answer (a service's stop, bounded by the lease).

Gossip has a peer dial each peer it hears of, and zenoh 1.10's close waits for every dial under way.
A peer that is stopping, or too busy to answer, when another stops (a restart; ``manami up``
stopping everything at once) is played here by a peer process stopped with SIGSTOP: the kernel
still takes the TCP connection, its zenoh never answers the handshake.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from protocol.bus import BusSettings, open_session
from services.testing import wait_until
from services.up.processes import free_port

pytestmark = pytest.mark.process

LEASE_MS = 1000
#: zenoh ids, chosen so that the closing peer is the one that dials ("greater-zid")
SILENT_ZID, CLOSING_ZID = "11", "ff"

SILENT_PEER = """
import sys, threading
from protocol.bus import BusSettings, open_session
session = open_session(
    BusSettings(connect=(sys.argv[1],), listen=(sys.argv[2],), lease_ms=int(sys.argv[3])), {"id": sys.argv[4]}
)
print("open", flush=True)
threading.Event().wait()
"""


def established_to(port: int) -> bool:
    """Whether a TCP connection to ``port`` on loopback is established (``/proc/net/tcp``)."""
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[2] == f"0100007F:{port:04X}" and fields[3] == "01":
            return True
    return False


@pytest.fixture
def router() -> Iterator[tuple[str, zenoh.Session]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session(BusSettings(mode="router", listen=(endpoint,), lease_ms=LEASE_MS))
    try:
        yield endpoint, session
    finally:
        session.close()


def test_a_peer_closes_within_a_lease_while_it_dials_a_peer_that_does_not_answer(
    router: tuple[str, zenoh.Session],
) -> None:
    endpoint, router_session = router
    silent_port = free_port()
    silent = subprocess.Popen(
        [sys.executable, "-c", SILENT_PEER, endpoint, f"tcp/127.0.0.1:{silent_port}", str(LEASE_MS), SILENT_ZID],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert silent.stdout is not None and silent.stdout.readline() == "open\n"
        wait_until(lambda: SILENT_ZID in {str(z) for z in router_session.info.peers_zid()}, 30, "the router to know it")
        silent.send_signal(signal.SIGSTOP)
        closing = open_session(BusSettings(connect=(endpoint,), lease_ms=LEASE_MS), {"id": CLOSING_ZID})
        # the router tells it of the silent peer: it dials it, the kernel takes the connection, nobody answers
        wait_until(lambda: established_to(silent_port), 30, "a dial to the silent peer")
        started = time.monotonic()
        closing.close()
        took = time.monotonic() - started
        # zenoh's default handshake timeout (10 s) held it that long; a lease is the bound now
        assert took < 2 * LEASE_MS / 1000, f"close took {took:.1f} s"
    finally:
        silent.kill()  # SIGKILL ends a stopped process too
        silent.wait()
        if silent.stdout is not None:
            silent.stdout.close()
