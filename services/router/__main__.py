"""``python -m services.router`` (or ``manami run router --listen tcp/0.0.0.0:7447``): a Zenoh router.

It listens on ``router.listen``; multicast scouting stays off (as everywhere in manami), gossip on so
the peers that connect to it find each other. With ``[bus.tls]`` set it accepts mutual TLS only
(``tls/`` endpoints) and enforces the access control of ``router.access_control`` (by default
deploy/zenoh/router-tls.json5): only the learner's identity may command, only the robot's may report.
"""

from __future__ import annotations

import logging
import sys
import threading

import msgspec

from protocol.bus import open_session
from protocol.tls import require_tls_endpoints
from services.common.config import Config
from services.common.security import ROUTER_TLS_CONFIG, access_control_config
from services.common.service import service_main

log = logging.getLogger(__name__)


def main(config: Config, stop: threading.Event) -> int:
    listen = config.bus.listen or config.router.listen
    settings = msgspec.structs.replace(config.bus, mode="router", listen=listen)
    if settings.tls.enabled:
        require_tls_endpoints("bus.listen" if config.bus.listen else "router.listen", listen)
        acl_file = config.router.access_control or ROUTER_TLS_CONFIG
        session = open_session(settings, {"access_control": access_control_config(acl_file)})
        log.info("router listening on %s (mutual TLS, access control of %s)", ", ".join(listen), acl_file)
    else:
        session = open_session(settings)
        log.info("router listening on %s", ", ".join(listen))
    try:
        stop.wait()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(service_main("router", main))
