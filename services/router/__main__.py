"""``python -m services.router`` (or ``manami run router --listen tcp/0.0.0.0:7447``): a Zenoh router.

It listens on ``router.listen``; multicast scouting stays off (as everywhere in manami), gossip on so
the peers that connect to it find each other. With ``[bus.tls]`` set it accepts mutual TLS only
(``tls/`` endpoints) and enforces the access control of ``router.access_control`` (by default
deploy/zenoh/router-tls.json5): only the learner's identity may command, only the robot's may report.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import msgspec

from protocol.bus import BusSettings, open_session
from protocol.tls import require_tls_endpoints
from services.common.config import Config
from services.common.security import ROUTER_TLS_CONFIG, access_control_config, check_identity
from services.common.service import end_process, service_main

log = logging.getLogger(__name__)


def router_settings(config: Config) -> tuple[BusSettings, dict[str, Any]]:
    """The router's bus settings and the config entries on top of them (the ACL, with TLS)."""
    listen = config.bus.listen or config.router.listen
    # bus.connect is where the services find this router (deploy/robot.toml sets it for them): the
    # router dialling it would dial itself
    settings = msgspec.structs.replace(config.bus, mode="router", listen=listen, connect=config.router.connect)
    if not settings.tls.enabled:
        return settings, {}
    require_tls_endpoints("bus.listen" if config.bus.listen else "router.listen", listen)
    require_tls_endpoints("router.connect", config.router.connect)
    return settings, {"access_control": access_control_config(config.router.access_control or ROUTER_TLS_CONFIG)}


def main(config: Config, stop: threading.Event) -> int:
    settings, extra = router_settings(config)
    check_identity("router", config.robot, settings.tls)
    session = open_session(settings, extra)
    security = f" (mutual TLS, access control of {config.router.access_control or ROUTER_TLS_CONFIG})" if extra else ""
    log.info("router listening on %s%s", ", ".join(settings.listen), security)
    try:
        stop.wait()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    end_process(service_main("router", main))
