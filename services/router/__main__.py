"""``python -m services.router`` (or ``manami run router --listen tcp/0.0.0.0:7447``): a Zenoh router.

It listens on ``router.listen``; multicast scouting stays off (as everywhere in manami), gossip on so
the peers that connect to it find each other.
"""

from __future__ import annotations

import logging
import sys
import threading

import msgspec

from protocol.bus import open_session
from services.common.config import Config
from services.common.service import service_main

log = logging.getLogger(__name__)


def main(config: Config, stop: threading.Event) -> int:
    listen = config.bus.listen or config.router.listen
    settings = msgspec.structs.replace(config.bus, mode="router", listen=listen)
    session = open_session(settings)
    log.info("router listening on %s", ", ".join(listen))
    try:
        stop.wait()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(service_main("router", main))
