"""The robot router's access control (ACL), and the deployed zenoh TLS config files.

The TLS entries every node needs are in ``protocol.tls`` (``protocol.bus`` adds them to each
session when ``[bus.tls]`` is set). The router (``manami run router``) adds the ACL on top::

    insert_entries(config, {"access_control": access_control(robots, [LEARNER_COMMON_NAME])})

The ACL is made from the service table (``services.certs.acl``) for the robots the router serves,
or read from the file ``router.access_control`` names (a fleet's, from ``manami certs --robots``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from deploy import packaged
from protocol.tls import CERT_FILE, SecurityConfigError, TlsSettings
from services.common.identities import ROBOT_COMMON_NAME, service_common_name

DEPLOY_ZENOH = packaged("zenoh")
ROUTER_TLS_CONFIG = DEPLOY_ZENOH / "router-tls.json5"
ROBOT_TLS_CONFIG = DEPLOY_ZENOH / "robot-tls.json5"
PC_TLS_CONFIG = DEPLOY_ZENOH / "pc-tls.json5"


def access_control_config(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``access_control`` section of the router config at ``path``."""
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


def own_identity(service: str, tls: TlsSettings) -> TlsSettings:
    """``bus.tls.dir`` naming a folder of identities, one a service (the robot/ folder of ``manami certs``,
    ``/etc/manami/tls`` on the robot), means ``service``'s own folder in it: one setting for the robot's
    config file (deploy/robot.toml), each service its own certificate."""
    folder = Path(tls.dir).expanduser() if tls.dir else None
    if folder is None or tls.cert or (folder / CERT_FILE).exists() or not (folder / service / CERT_FILE).is_file():
        return tls
    return msgspec.structs.replace(tls, dir=str(folder / service))


def check_identity(service: str, robot: str, tls: TlsSettings) -> None:
    """Refuse, naming the file, a TLS identity made for another role, another service or another robot.

    The router's ACL would otherwise drop what the process sends without a word: a learner host given
    a robot's identity would send commands nobody hears, a service given another's identity could
    send nothing of its own. Identities of unknown role (no OU, a CN that is none of manami's) are
    left to the ACL.
    """
    files = tls.files()
    if files is None:
        return
    try:
        from services.common.certificates import common_name_of, role_of
    except ImportError:  # without the security extra the ACL alone decides
        return
    try:
        pem = files.cert.read_bytes()
        role, name = role_of(pem), common_name_of(pem)
    except (OSError, ValueError) as exc:
        raise SecurityConfigError(f"{files.cert}: cannot read the certificate: {exc}") from exc
    if role is None:
        return
    wanted = {"learner": "learner", "router": "router"}.get(service, "robot")
    if name == ROBOT_COMMON_NAME:
        raise SecurityConfigError(
            f"bus.tls: {files.cert} is the identity {ROBOT_COMMON_NAME!r} all of a robot's services shared, which the"
            f" router's access control no longer knows; make one identity per service with manami certs and give"
            f" the {service} its own folder (robot/{service}/)"
        )
    if role != wanted:
        how = "manami certs --robots ... --learners HOST" if service == "learner" else "manami certs"
        raise SecurityConfigError(
            f"bus.tls: {files.cert} is the identity of {role} {name!r}, but this is the {service} of robot {robot!r},"
            f" which needs a {wanted}'s identity (made by {how}); the router's access control would drop"
            " everything it sends"
        )
    if role == "robot" and name != service_common_name(service, robot):
        raise SecurityConfigError(
            f"bus.tls: {files.cert} is the identity {name!r}, but this is the {service} of robot {robot!r}, whose"
            f" identity is {service_common_name(service, robot)!r}: the router lets each identity send only its own"
            f" service's keys of its own robot (use the {service}/ folder of the robot's identities from manami certs)"
        )
