"""protocol.schemas: one object JSON Schema per message type (what Foxglove and the recordings show)."""

from __future__ import annotations

import json
import typing

import jsonschema
import pytest

from protocol import keys
from protocol.codec import encode_json
from protocol.messages import BusMessage, ControlCommand, StepRecord
from protocol.schemas import MESSAGE_TYPES, key_types, object_schema, schema_name
from services.testing import step_record


def test_every_message_type_has_an_object_schema_with_its_defs_resolved() -> None:
    assert set(MESSAGE_TYPES) == set(typing.get_args(BusMessage))
    for kind in MESSAGE_TYPES:
        schema = object_schema(kind)
        assert schema["type"] == "object" and "$ref" not in schema, kind
        assert schema["title"] == schema_name(kind)
        jsonschema.Draft202012Validator.check_schema(schema)
    step_schema = object_schema(StepRecord)
    assert {"reward", "talk_seconds", "forgot", "degraded"} <= set(step_schema["properties"])
    assert "Emotion" in step_schema["$defs"]  # the nested $ref resolves against the carried $defs
    validator = jsonschema.Draft202012Validator(step_schema)
    validator.validate(json.loads(encode_json(step_record())))
    with pytest.raises(jsonschema.ValidationError):
        validator.validate(dict(json.loads(encode_json(step_record())), emotion="bored"))


def test_each_data_key_of_a_robot_names_its_type() -> None:
    table = key_types("r1")
    assert table[keys.step("r1")] is StepRecord and table[keys.control("r1")] is ControlCommand
    assert len(table) == 13  # action, step, pose, response, control, 3 readings, 3 sense requests, 2 done
