"""Every service of a robot, in one table: its name, what it is, and the module that runs it.

The launch order (``manami up``), ``manami run``'s choices, the config's service names, the key
publishers (``protocol/keys.py``), the fault tools' robot services and the ACL's publishing rights
(``deploy/zenoh/router-tls.json5``, checked against this table by tests/protocol/test_tables.py)
all come from here. A sensor's service is also named in the sensor table (``protocol/sensors.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Kind = Literal["router", "sensor", "actuator", "participant", "web", "learner"]


@dataclass(frozen=True)
class ServiceSpec:
    """``name``: the service, its config section and its key segment. ``module``: ``python -m`` runs it.
    ``identity``: the TLS identity whose certificate it shows (``""``: the router, which has none of its own)."""

    name: str
    kind: Kind
    module: str
    identity: Literal["robot", "learner", ""] = "robot"


def _spec(name: str, kind: Kind, identity: Literal["robot", "learner", ""] = "robot") -> ServiceSpec:
    return ServiceSpec(name, kind, f"services.{name}", identity)


#: in launch order: the router first, the sensors, actuators and participant, the learner last
#: (it waits for the others' liveliness tokens)
SERVICES: tuple[ServiceSpec, ...] = (
    _spec("router", "router", ""),
    _spec("audio", "sensor"),
    _spec("range", "sensor"),
    _spec("vision", "sensor"),
    _spec("motion", "actuator"),
    _spec("voice", "actuator"),
    _spec("participant", "participant"),
    _spec("web", "web"),  # the browser body's pages (manami up --body browser), not started otherwise
    _spec("learner", "learner", "learner"),
)


def names(services: tuple[ServiceSpec, ...] = SERVICES, *kinds: Kind) -> tuple[str, ...]:
    """The names of ``services`` (of ``kinds`` only, when given), in table order."""
    return tuple(s.name for s in services if not kinds or s.kind in kinds)


def service(name: str, services: tuple[ServiceSpec, ...] = SERVICES) -> ServiceSpec:
    for spec in services:
        if spec.name == name:
            return spec
    raise KeyError(f"no service {name!r}; the services are {list(names(services))}")


SERVICE_NAMES: tuple[str, ...] = names()
SENSOR_SERVICES: tuple[str, ...] = names(SERVICES, "sensor")
ACTUATOR_SERVICES: tuple[str, ...] = names(SERVICES, "actuator")
#: the services on the robot around the learner (the participant stands in for the person)
ROBOT_SERVICES: tuple[str, ...] = names(SERVICES, "sensor", "actuator", "participant")
#: the services that put on keys (the router does not): the learner first, then the robot's
PUBLISHERS: tuple[str, ...] = (*names(SERVICES, "learner"), *ROBOT_SERVICES, *names(SERVICES, "web"))
#: what ``manami up`` starts by default: every service but the browser body's web service
UP_SERVICES: tuple[str, ...] = tuple(s for s in SERVICE_NAMES if s != "web")
#: the services a step needs by default (the learner's ``wait_for``)
STEP_SERVICES: tuple[str, ...] = names(SERVICES, "sensor", "actuator")
