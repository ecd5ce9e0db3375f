"""Every Zenoh key expression manami uses: the service table's keys with the robot's prefix on.

Scheme: ``manami/<robot>/<publisher>/<topic...>``

- ``<robot>``: the robot id (config ``robot``), so one Zenoh network can carry a fleet.
- ``<publisher>``: the one service that PUTs on the key: learner, audio, range, vision, motion,
  voice, participant or web (``control/`` is the operator's). Access control follows from it: only
  the learner's identity may put on ``manami/*/learner/**``, only the robot's services on theirs.

The keys after ``manami/<robot>/``, with their message types, publishers and listeners, are the
table of ``protocol/services.py``; docs/dataflow.md (``manami dataflow``) shows them as a graph.
"""

from __future__ import annotations

# the names and the relative keys come from the tables (protocol/services.py, protocol/sensors.py)
from protocol import services as _table
from protocol.messages import is_robot_id
from protocol.sensors import SERVICE_OF_SENSOR
from protocol.services import ACTUATOR_SERVICES, AVATAR, PUBLISHERS, SENSOR_SERVICES

ROOT = "manami"


def prefix(robot: str) -> str:
    return f"{ROOT}/{robot}"


def at(robot: str, key: str) -> str:
    """A key of the service table (``learner/action``) for ``robot`` (``*``: any robot)."""
    return f"{ROOT}/{robot}/{key}"


def action(robot: str) -> str:
    return at(robot, _table.ACTION)


def sense(robot: str, sensor: str) -> str:
    return at(robot, _table.sense_key(sensor))


def step(robot: str) -> str:
    return at(robot, _table.STEP)


def tables(robot: str) -> str:
    """The learner's tables after its last step (``LearnerTables``): put after each step, answered to a get."""
    return at(robot, _table.TABLES)


def reading(robot: str, sensor: str, service: str | None = None) -> str:
    """The key a sensor's reading is published on: ``audio/talk``, ``range/distance``, ``vision/emotion``
    (``<service>/<sensor>``; ``service`` None: the sensor's service in the sensor table)."""
    return at(robot, _table.reading_key(sensor, SERVICE_OF_SENSOR[sensor] if service is None else service))


def control(robot: str) -> str:
    """Operator controls (pause, resume, stop, rest, marker); ``control`` is not a service."""
    return at(robot, _table.CONTROL)


def web(robot: str, topic: str) -> str:
    """What the web service puts from the avatar page: ``frame``, ``audio``, ``done``."""
    return at(robot, _table.web_key(topic))


def cue(robot: str, service: str) -> str:
    """Where motion's or voice's browser back-end puts the avatar page's cues."""
    return at(robot, _table.cue_key(service))


def done(robot: str, service: str) -> str:
    return at(robot, _table.done_key(service))


def pose(robot: str) -> str:
    return at(robot, _table.POSE)


def response(robot: str) -> str:
    return at(robot, _table.RESPONSE)


def alive(robot: str, service: str) -> str:
    return at(robot, _table.alive_key(service))


def alive_any(robot: str) -> str:
    return at(robot, _table.ANY_ALIVE)


def status(robot: str, service: str) -> str:
    return at(robot, _table.status_key(service))


def everything(robot: str) -> str:
    return at(robot, _table.EVERYTHING)


def service_of_key(key: str) -> str:
    """The publisher segment of a manami key (``manami/r1/range/alive`` -> ``range``)."""
    parts = key.split("/")
    return parts[2] if len(parts) > 2 and parts[0] == ROOT else ""


def robot_of_key(key: str) -> str:
    """The robot of a manami key (``manami/r1/range/alive`` -> ``r1``); ``""`` when the key's robot
    segment is not a robot id (``manami/../audio/alive``: the rule of config ids, ``is_robot_id``), so
    no segment taken off the bus becomes a robot, a folder or a session unchecked."""
    parts = key.split("/")
    return parts[1] if len(parts) > 1 and parts[0] == ROOT and is_robot_id(parts[1]) else ""


def absolute(robot: str, key: str) -> str:
    """A key as typed by a user: ``learner/step`` means ``manami/<robot>/learner/step``."""
    return key if key.startswith(f"{ROOT}/") or key == ROOT or key.startswith("**") else f"{ROOT}/{robot}/{key}"


__all__ = [
    "ACTUATOR_SERVICES",
    "AVATAR",
    "PUBLISHERS",
    "ROOT",
    "SENSOR_SERVICES",
    "SERVICE_OF_SENSOR",
    "absolute",
    "action",
    "alive",
    "alive_any",
    "at",
    "control",
    "cue",
    "done",
    "everything",
    "pose",
    "prefix",
    "reading",
    "response",
    "robot_of_key",
    "sense",
    "service_of_key",
    "status",
    "step",
    "tables",
    "web",
]
