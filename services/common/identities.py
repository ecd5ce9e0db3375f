"""The names of the identities a manami CA issues (``services.certs``), which the router's ACL grants
rights to and each service checks its own against (``services.common.security``). Pure: no
cryptography, so ``manami certs --help`` works in an install without the ``security`` extra."""

from __future__ import annotations

#: The identities the router's ACL knows. Changing them means changing the ACL too.
#: ``manami-robot``: the one identity all of a robot's services shared before each had its own
#: (``service_common_name``); the router's ACL grants it nothing now.
ROBOT_COMMON_NAME = "manami-robot"
LEARNER_COMMON_NAME = "manami-learner"
ROUTER_COMMON_NAME = "manami-router"
CA_COMMON_NAME = "manami certificate authority"

#: What an identity is, in its certificate's organizational unit (OU): a fleet's ACL names robots by
#: their CN (the robot id), so the role cannot be told from the CN alone
ROBOT_ROLE, LEARNER_ROLE, ROUTER_ROLE = "robot", "learner", "router"
ROLES = (ROBOT_ROLE, LEARNER_ROLE, ROUTER_ROLE)
#: the roles of the single-robot identities, whose certificates (made before roles) carry no OU
LEGACY_ROLES = {ROBOT_COMMON_NAME: ROBOT_ROLE, LEARNER_COMMON_NAME: LEARNER_ROLE}


def service_common_name(service: str, robot: str) -> str:
    """The CN of one service of one robot (``vision.r1``): the router's ACL grants it that service's row
    of the table for that robot. A ``.`` is in no robot id or service name, so the CN names both."""
    return f"{service}.{robot}"


def parse_service_common_name(common_name: str) -> tuple[str, str] | None:
    """``(service, robot)`` of a CN made by ``service_common_name``; ``None``: not a service's CN."""
    service, dot, robot = common_name.partition(".")
    return (service, robot) if dot and service and robot and "." not in robot else None


#: Always in the robot's certificate: the robot's own services and the tests reach its router here.
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")

DEFAULT_DAYS = 825
