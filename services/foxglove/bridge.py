"""The Foxglove bridge's pure core: what a bus message or a liveliness change shows as a Log line,
and what a Foxglove service call sends to the robot. No bus, no WebSocket server here.

- Channels: each key is a channel whose topic is the key itself (as in ``manami record``), with the
  object schema of its message type (``protocol.schemas``); messages are the bus messages as JSON.
- Log lines (``foxglove.Log`` on ``LOG_TOPIC``; ``manami record`` writes those of the steps too): a step that forgot (the Q-table was reset), a
  degraded step (a sensor that gave no reading, an actuator that did not report), an operator's
  marker, a service that left the bus and one that came back (a restart).
- Services ``pause``, ``resume``, ``stop``, ``rest``, ``marker``: each sends a ``ControlCommand``
  (source ``"foxglove"``) on ``keys.control(robot)``, the message the browser console sends.
  Request: JSON ``{"robot": "r1", "note": "...", "step": 12}``, every field optional when one
  robot is bridged (the robot is then the bridged one); the response is the command sent, as JSON.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import msgspec

from protocol import keys
from protocol.codec import encode_json
from protocol.messages import CONTROL_KINDS, ControlCommand, StepRecord

LOG_TOPIC = "manami/log"
#: every robot (``manami foxglove --all-robots``)
ALL_ROBOTS = "*"


class Level:
    """foxglove.messages.LogLevel's member names, kept here so the core needs no foxglove import."""

    INFO = "Info"
    WARNING = "Warning"


#: foxglove.Log's level numbers (its schema's LogLevel enum)
LEVEL_NUMBERS: dict[str, int] = {Level.INFO: 2, Level.WARNING: 3}
#: foxglove.Log as JSON Schema (the fields manami writes), for recordings: a viewer's Log panel reads it
LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
        },
        "level": {"type": "integer", "minimum": 0, "maximum": 5},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
}


@dataclass(frozen=True, slots=True)
class LogLine:
    level: str  # a Level
    message: str
    name: str  # the robot and service it is about: "r1/learner"
    time: float  # seconds since the epoch


def log_json(line: LogLine) -> bytes:
    """A log line as foxglove.Log in JSON (what ``manami record`` writes on ``LOG_TOPIC``)."""
    seconds = math.floor(line.time)
    nanoseconds = min(999_999_999, round((line.time - seconds) * 1e9))  # t * 1e9 would lose the ns in a float
    return msgspec.json.encode(
        {
            "timestamp": {"sec": seconds, "nsec": nanoseconds},
            "level": LEVEL_NUMBERS[line.level],
            "message": line.message,
            "name": line.name,
            "file": "",
            "line": 0,
        }
    )


def step_log_lines(key: str, message: object) -> list[LogLine]:
    """The log lines a bus message gives: only step records that forgot or were degraded."""
    if not isinstance(message, StepRecord):
        return []
    name = f"{message.robot}/learner"
    lines = []
    if message.forgot:
        lines.append(
            LogLine(
                Level.INFO,
                f"step {message.step}: forgot, the {message.algorithm} Q-table was reset",
                name,
                message.time,
            )
        )
    if message.degraded:
        parts = []
        if message.degraded_sensors:
            parts.append("no reading from " + ", ".join(message.degraded_sensors))
        if message.missing_actuators:
            parts.append("not done: " + ", ".join(message.missing_actuators))
        lines.append(
            LogLine(
                Level.WARNING, f"step {message.step}: degraded ({'; '.join(parts) or 'degraded'})", name, message.time
            )
        )
    for marker in message.markers:
        lines.append(
            LogLine(
                Level.INFO,
                f"step {message.step}: marker {marker.note!r}" + (f" from {marker.source}" if marker.source else ""),
                name,
                marker.time,
            )
        )
    return lines


class Presence:
    """Services coming and going on the bus, from their liveliness tokens: a return is a restart."""

    def __init__(self) -> None:
        self.alive: set[str] = set()
        self.left: set[str] = set()
        self.restarts: dict[str, int] = {}

    def change(self, key: str, up: bool, now: float | None = None) -> LogLine:
        robot, service = keys.robot_of_key(key), keys.service_of_key(key)
        who = f"{robot}/{service}"
        stamp = time.time() if now is None else now
        if not up:
            self.alive.discard(who)
            self.left.add(who)
            return LogLine(Level.WARNING, f"{service} left the bus", who, stamp)
        self.alive.add(who)
        if who in self.left:
            self.left.discard(who)
            self.restarts[who] = self.restarts.get(who, 0) + 1
            return LogLine(Level.WARNING, f"{service} is back (restart {self.restarts[who]})", who, stamp)
        return LogLine(Level.INFO, f"{service} is on the bus", who, stamp)


class ServiceCall(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A Foxglove service call's request (every field optional)."""

    robot: str = ""
    note: str = ""
    step: int = 0


#: the request schema offered to Foxglove's Service Call panel
REQUEST_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "manami.ServiceCall",
    "properties": {
        "robot": {"type": "string", "description": "the robot (needed when every robot is bridged)"},
        "note": {"type": "string", "description": "for marker: the note that lands in the step log"},
        "step": {"type": "integer", "minimum": 0, "description": "the step the operator last saw"},
    },
    "additionalProperties": False,
}
SERVICES: tuple[str, ...] = CONTROL_KINDS


class BadServiceCall(ValueError):
    """A service call that cannot become a control message; the text says why."""


def control_of_call(service: str, payload: bytes, bridged: str, now: float | None = None) -> tuple[str, ControlCommand]:
    """(key, command) a call of ``service`` sends; ``bridged`` is the robot bridged or ``ALL_ROBOTS``."""
    if service not in SERVICES:
        raise BadServiceCall(f"no service {service!r}; the services are {', '.join(SERVICES)}")
    try:
        call = msgspec.json.decode(payload or b"{}", type=ServiceCall)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise BadServiceCall(f"{service}: the request is not {{robot, note, step}}: {exc}") from None
    robot = call.robot or ("" if bridged == ALL_ROBOTS else bridged)
    if not robot:
        raise BadServiceCall(f"{service}: every robot is bridged; the request must name its robot")
    if bridged != ALL_ROBOTS and robot != bridged:
        raise BadServiceCall(f"{service}: this bridge serves robot {bridged!r}, not {robot!r}")
    try:
        command = msgspec.convert(
            {
                "robot": robot,
                "command": service,
                "step": call.step,
                "note": call.note,
                "time": time.time() if now is None else now,
                "source": "foxglove",
            },
            ControlCommand,
        )
    except msgspec.ValidationError as exc:
        raise BadServiceCall(f"{service}: {exc}") from None
    return keys.control(robot), command


def response_of(command: ControlCommand) -> bytes:
    return encode_json(command)
