"""One JSON Schema per message type, for viewers (Foxglove, Lichtblick) and recordings (MCAP).

A viewer offers message paths such as ``.reward`` only for a channel whose schema is an object, so
each key gets the schema of its own message type rather than the ``oneOf`` union of them all.
``msgspec.json.schema`` returns a top-level ``$ref`` into ``$defs``; ``object_schema`` puts the
referenced object at the top and carries ``$defs`` along, so the nested references (``Emotion``)
still resolve.
"""

from __future__ import annotations

import typing
from functools import cache
from typing import Any

import msgspec

from protocol import keys
from protocol.messages import (
    ActionCommand,
    ActuatorDone,
    ArmsPose,
    BusMessage,
    ControlCommand,
    DistanceReading,
    EmotionReading,
    ParticipantResponse,
    SenseRequest,
    StepRecord,
    TalkReading,
)

#: every bus message type
MESSAGE_TYPES: tuple[type, ...] = typing.get_args(BusMessage)
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"


def schema_name(kind: type) -> str:
    """The schema's name in a recording or a live channel: ``manami.StepRecord``."""
    return f"manami.{kind.__name__}"


@cache
def object_schema(kind: type) -> dict[str, Any]:
    """The JSON Schema of ``kind`` as an object at the top level, its ``$defs`` carried along."""
    document = msgspec.json.schema(kind)
    definitions = dict(document.get("$defs", {}))
    reference = document.get("$ref")
    if reference is None:
        top = dict(document)
    else:
        top = dict(definitions[reference.rsplit("/", 1)[-1]])
    top.pop("$defs", None)
    if definitions:
        top["$defs"] = definitions
    top["title"] = schema_name(kind)
    return top


@cache
def schema_bytes(kind: type) -> bytes:
    return msgspec.json.encode(object_schema(kind))


def key_types(robot: str) -> dict[str, type]:
    """The message type of each data key of ``robot`` (the table in ``protocol.keys``)."""
    table: dict[str, type] = {
        keys.action(robot): ActionCommand,
        keys.step(robot): StepRecord,
        keys.pose(robot): ArmsPose,
        keys.response(robot): ParticipantResponse,
        keys.control(robot): ControlCommand,
        keys.reading(robot, "talk"): TalkReading,
        keys.reading(robot, "distance"): DistanceReading,
        keys.reading(robot, "emotion"): EmotionReading,
    }
    for sensor in keys.SERVICE_OF_SENSOR:
        table[keys.sense(robot, sensor)] = SenseRequest
    for service in keys.ACTUATOR_SERVICES:
        table[keys.done(robot, service)] = ActuatorDone
    return table
