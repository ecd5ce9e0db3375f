"""Every Zenoh key expression manami uses, in one place.

Scheme: ``manami/<robot>/<publisher>/<topic...>``

- ``<robot>``: the robot id (config ``robot``), so one Zenoh network can carry a fleet.
- ``<publisher>``: the one service that PUTs on the key: learner, audio, range, vision, motion,
  voice or participant. Access control follows from it: only the learner's identity may put on
  ``manami/*/learner/**``, only the robot's sensor and actuator services on theirs.

| key (after ``manami/<robot>/``) | message | publisher -> listeners |
|---|---|---|
| ``learner/action`` | ActionCommand | learner -> motion, voice, participant |
| ``learner/sense/talk`` | SenseRequest | learner -> audio |
| ``learner/sense/distance`` | SenseRequest | learner -> range |
| ``learner/sense/emotion`` | SenseRequest | learner -> vision |
| ``learner/step`` | StepRecord | learner -> monitors, ``manami echo``/``record`` |
| ``audio/talk`` | TalkReading | audio -> learner |
| ``range/distance`` | DistanceReading | range -> learner |
| ``vision/emotion`` | EmotionReading | vision -> learner |
| ``motion/done``, ``voice/done`` | ActuatorDone | motion, voice -> learner |
| ``participant/response`` | ParticipantResponse | participant -> simulated audio, range, vision; also a |
| | | queryable (``?step=N``) for a sensor that missed the push |
| ``motion/pose`` | ArmsPose | motion -> monitors, tests; also a queryable (the pose now) |
| ``control/command`` | ControlCommand | an operator (console, Foxglove, ``manami inject``) -> learner, motion |
| ``web/frame`` | CameraFrame | web (the avatar page's camera) -> vision, range browser back-ends |
| ``web/level`` | MicLevel | web (the avatar page's microphone) -> audio browser back-end |
| ``web/done`` | AvatarDone | web (the avatar page) -> motion, voice browser back-ends |
| ``motion/cue``, ``voice/cue`` | AvatarCue | motion, voice browser back-ends -> web -> the avatar page |
| ``avatar/alive`` | liveliness token | web, while an avatar page is connected (a learner may wait for it) |
| ``<service>/alive`` | liveliness token (no payload) | every service; the learner watches them |
| ``<service>/status`` | ServiceStatus (queryable) | every service answers a get with its counters |
"""

from __future__ import annotations

# the names come from the tables (protocol/services.py, protocol/sensors.py), re-exported here
from protocol.messages import is_robot_id
from protocol.sensors import SERVICE_OF_SENSOR
from protocol.services import ACTUATOR_SERVICES, PUBLISHERS, SENSOR_SERVICES

ROOT = "manami"
#: the liveliness token the web service holds while an avatar page is connected
AVATAR = "avatar"


def prefix(robot: str) -> str:
    return f"{ROOT}/{robot}"


def action(robot: str) -> str:
    return f"{ROOT}/{robot}/learner/action"


def sense(robot: str, sensor: str) -> str:
    return f"{ROOT}/{robot}/learner/sense/{sensor}"


def step(robot: str) -> str:
    return f"{ROOT}/{robot}/learner/step"


def reading(robot: str, sensor: str, service: str | None = None) -> str:
    """The key a sensor's reading is published on: ``audio/talk``, ``range/distance``, ``vision/emotion``
    (``<service>/<sensor>``; ``service`` None: the sensor's service in the sensor table)."""
    return f"{ROOT}/{robot}/{SERVICE_OF_SENSOR[sensor] if service is None else service}/{sensor}"


def control(robot: str) -> str:
    """Operator controls (pause, resume, stop, rest, marker); ``control`` is not a service."""
    return f"{ROOT}/{robot}/control/command"


def web(robot: str, topic: str) -> str:
    """What the web service puts from the avatar page: ``frame``, ``level``, ``done``."""
    return f"{ROOT}/{robot}/web/{topic}"


def cue(robot: str, service: str) -> str:
    """Where motion's or voice's browser back-end puts the avatar page's cues."""
    return f"{ROOT}/{robot}/{service}/cue"


def done(robot: str, service: str) -> str:
    return f"{ROOT}/{robot}/{service}/done"


def pose(robot: str) -> str:
    return f"{ROOT}/{robot}/motion/pose"


def response(robot: str) -> str:
    return f"{ROOT}/{robot}/participant/response"


def alive(robot: str, service: str) -> str:
    return f"{ROOT}/{robot}/{service}/alive"


def alive_any(robot: str) -> str:
    return f"{ROOT}/{robot}/*/alive"


def status(robot: str, service: str) -> str:
    return f"{ROOT}/{robot}/{service}/status"


def everything(robot: str) -> str:
    return f"{ROOT}/{robot}/**"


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
    "web",
]
