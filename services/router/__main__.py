"""``python -m services.router`` (or ``manami run router --listen tcp/0.0.0.0:7447``): a Zenoh router.

It listens on ``router.listen``; multicast scouting stays off (as everywhere in manami), gossip on so
the peers that connect to it find each other. With ``[bus.tls]`` set it accepts mutual TLS only
(``tls/`` endpoints) and enforces an access control made from the service table for the robots it serves
(services/certs/acl.py: each service's identity may send and hear only its row's keys), or the one in
the file ``router.access_control`` names (a fleet's, made by ``manami certs --robots``).
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import msgspec

from protocol.bus import BusSettings, open_session
from protocol.tls import require_tls_endpoints
from services.router.settings import RouterConfig
from services.common.identities import LEARNER_COMMON_NAME
from services.common.security import access_control_config, check_identity
from services.common.service import end_process, wait_for_stop

log = logging.getLogger(__name__)


def router_settings(config: RouterConfig) -> tuple[BusSettings, dict[str, Any]]:
    """The router's bus settings and the config entries on top of them (the ACL, with TLS)."""
    listen = config.bus.listen or config.router.listen
    # bus.connect is where the services find this router (deploy/robot.toml sets it for them): the
    # router dialling it would dial itself
    settings = msgspec.structs.replace(config.bus, mode="router", listen=listen, connect=config.router.connect)
    if not settings.tls.enabled:
        return settings, {}
    require_tls_endpoints("bus.listen" if config.bus.listen else "router.listen", listen)
    require_tls_endpoints("router.connect", config.router.connect)
    if config.router.access_control:
        return settings, {"access_control": access_control_config(config.router.access_control)}
    from services.certs.acl import access_control

    return settings, {"access_control": access_control(config.served_robots, [LEARNER_COMMON_NAME])}


def acl_source(config: RouterConfig) -> str:
    """Where the router's access control comes from, for its log."""
    if config.router.access_control:
        return f"access control of {config.router.access_control}"
    return f"access control of the service table for robot {', '.join(config.served_robots)}"


def main(config: RouterConfig, stop: threading.Event) -> int:
    settings, extra = router_settings(config)
    check_identity("router", config.robot, settings.tls)
    session = open_session(settings, extra)
    security = f" (mutual TLS, {acl_source(config)})" if extra else ""
    log.info("router listening on %s%s", ", ".join(settings.listen), security)
    try:
        wait_for_stop(stop)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    from services.run import service_main  # python -m services.router is an entry point, manami run router's

    end_process(service_main("router", main))
