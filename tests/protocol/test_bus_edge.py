"""Input at the bus's edge: NaN and inf refused at every depth of a message; one robot id rule for the
config, every message and a key's robot segment."""

from __future__ import annotations

import math
import re
from typing import Any

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import keys
from protocol.codec import BadPayload, decode_checked, encode
from protocol.messages import (
    ArmsPose,
    AvatarCue,
    BusMessage,
    CameraFrame,
    ControlCommand,
    Marker,
    StepRecord,
    TalkReading,
    is_robot_id,
)
from services.common.config import ConfigError
from services.config import load_config
from services.testing import step_record

NAN, INF = math.nan, math.inf


def cue(**fields: Any) -> AvatarCue:
    return AvatarCue(robot="r1", cue=1, part="motion", **fields)


@pytest.mark.parametrize(
    ("message", "fault"),
    [
        (cue(poses=((NAN, INF, -5000),)), "poses[0][0] is nan"),
        (cue(poses=((10.0, 20.0, 1.0), (10.0, -INF, 1.0))), "poses[1][1] is -inf"),
        (step_record(readings={"light": 0.5, "heat": INF}), "readings['heat'] is inf"),
        (step_record(markers=(Marker(time=1.0, note="a"), Marker(time=NAN, note="b"))), "markers[1].time is nan"),
        (step_record(talk_seconds=NAN), "talk_seconds is nan"),
        (step_record(score=-INF), "score is -inf"),
        (ArmsPose(robot="r1", step=1, left=INF, right=0.0, at_rest=False), "left is inf"),
        # a lower bound alone lets inf through msgspec: the codec refuses it
        (ControlCommand(robot="r1", command="marker", time=INF), "time is inf"),
        (CameraFrame(robot="r1", jpeg=b"\xff\xd8", taken=INF), "taken is inf"),
    ],
    ids=[
        "nan-pose",
        "minus-inf-pose",
        "inf-reading",
        "nan-marker",
        "nan-talk",
        "inf-score",
        "inf-arm",
        "inf-control-time",
        "inf-frame-time",
    ],
)
def test_nan_and_inf_are_refused_at_every_depth_naming_where(message: Any, fault: str) -> None:
    payload = encode(message)
    for kind in (type(message), BusMessage):
        with pytest.raises(BadPayload, match=rf"^{re.escape(fault)}, not a finite number$"):
            decode_checked(payload, kind)


def test_finite_values_however_large_pass_even_where_their_sum_is_not_finite() -> None:
    # the codec clears a row of floats by its sum; 1e308 + 1e308 overflows, the values are fine
    big = cue(poses=((1e308, 1e308, 1.0), (-1e308, 5.0, 0.0)))
    assert decode_checked(encode(big), AvatarCue) == big
    record = step_record(readings={"a": 1e308, "b": 1e308, "c": "x", "d": True, "e": None})
    assert decode_checked(encode(record), StepRecord) == record


def _non_finite_anywhere(value: Any) -> bool:
    """The test's own walk over a whole decoded value (not the codec's)."""
    if isinstance(value, float):
        return not math.isfinite(value)
    if isinstance(value, msgspec.Struct):
        return any(_non_finite_anywhere(getattr(value, f)) for f in value.__struct_fields__)
    if isinstance(value, tuple | list):
        return any(map(_non_finite_anywhere, value))
    if isinstance(value, dict):
        return any(map(_non_finite_anywhere, value.values()))
    return False


floats = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=200, deadline=None)
@given(
    poses=st.lists(st.tuples(floats, floats, floats), max_size=64),
    readings=st.dictionaries(st.text(max_size=4), floats | st.text(max_size=3) | st.booleans() | st.none(), max_size=6),
)
def test_a_message_is_refused_exactly_when_it_holds_nan_or_inf_somewhere(poses, readings) -> None:
    for message in (cue(poses=tuple(poses)), step_record(readings=readings)):
        try:
            decoded = decode_checked(encode(message), BusMessage)
        except BadPayload as error:
            assert _non_finite_anywhere(message), error
            assert "not a finite number" in str(error)
        else:
            assert not _non_finite_anywhere(message) and not _non_finite_anywhere(decoded)


GOOD_IDS = ("r1", "manami", "R-2_b", "a" * 64)
BAD_IDS = ("", "..", ".", "a/b", "r1\n", "\nr1", "a" * 65, "r 1", "r1.x", "ロボ", "r1\x00")


@pytest.mark.parametrize("robot", GOOD_IDS + BAD_IDS, ids=repr)
def test_one_robot_id_rule_for_the_config_every_message_and_a_keys_robot_segment(robot: str) -> None:
    good = robot in GOOD_IDS
    assert is_robot_id(robot) is good
    if "/" not in robot:  # "a/b" is two segments of a key
        assert keys.robot_of_key(f"manami/{robot}/audio/alive") == (robot if good else "")
    payload = msgspec.msgpack.encode({"type": "talk", "robot": robot, "step": 1})
    if good:
        assert decode_checked(payload, TalkReading).robot == robot
        assert load_config(environ={}, overrides={"robot": robot, "robots": [robot]}).robot == robot
    else:
        with pytest.raises(BadPayload, match="robot"):
            decode_checked(payload, TalkReading)
        for field, value in (("robot", robot), ("robots", [robot])):
            with pytest.raises(ConfigError, match=field):
                load_config(environ={}, overrides={field: value})
