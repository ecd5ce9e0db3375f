"""The robot router's access control (ACL), and the deployed zenoh TLS config files.

The TLS entries every node needs are in ``protocol.tls`` (``protocol.bus`` adds them to each
session when ``[bus.tls]`` is set). The router (``manami run router``) adds the ACL on top::

    insert_entries(config, {"access_control": access_control_config()})

The ACL itself lives in ``deploy/zenoh/router-tls.json5`` (the one copy); ``access_control_config``
reads it from there, or from the file ``router.access_control`` names.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import zenoh

from protocol.tls import SecurityConfigError

DEPLOY_ZENOH = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
ROUTER_TLS_CONFIG = DEPLOY_ZENOH / "router-tls.json5"
ROBOT_TLS_CONFIG = DEPLOY_ZENOH / "robot-tls.json5"
PC_TLS_CONFIG = DEPLOY_ZENOH / "pc-tls.json5"


def access_control_config(path: str | os.PathLike[str] = ROUTER_TLS_CONFIG) -> dict[str, Any]:
    """The ``access_control`` section of the router config at ``path`` (by default the deployed one)."""
    config = load_config(path)
    acl: dict[str, Any] = json.loads(config.get_json("access_control"))
    if not acl.get("enabled"):
        raise SecurityConfigError(f"{path}: access_control is not enabled")
    return acl


def load_config(path: str | os.PathLike[str]) -> zenoh.Config:
    """A zenoh config from a JSON5 file; a bad or missing file raises naming it."""
    if not Path(path).is_file():
        raise SecurityConfigError(f"{path}: no such zenoh config file")
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise SecurityConfigError(f"{path}: not a valid zenoh config: {exc}") from exc
