"""The contract: key scheme, messages, checked decoding, the drop counter, the Zenoh config."""

from __future__ import annotations

import json

import logging
import math

import msgspec
import pytest

from protocol import keys
from protocol.bus import BusSettings, Counters, resolved_mode, zenoh_config
from protocol.catalogue import load_catalogue
from protocol.codec import BadPayload, decode_checked, encode
from protocol.messages import (
    ActionCommand,
    ActuatorDone,
    BusMessage,
    ControlCommand,
    DistanceReading,
    Emotion,
    EmotionReading,
    ParticipantResponse,
    SenseRequest,
    ServiceStatus,
    StepRecord,
    TalkReading,
)

ACTION = load_catalogue().actions[0]
GOOD = [
    ActionCommand(robot="r1", step=1, category=0, action=ACTION),
    ActuatorDone(robot="r1", step=1, service="motion"),
    SenseRequest(robot="r1", step=1, sensor="talk", timeout=60.0),
    TalkReading(robot="r1", step=1, seconds=9.0),
    TalkReading(robot="r1", step=1),
    DistanceReading(robot="r1", step=1, cm=35.5),
    EmotionReading(robot="r1", step=1, emotion=Emotion.NO_FACE),
    ParticipantResponse(
        robot="r1", step=1, action=ACTION.id, talk_seconds=6.0, distance_cm=30.0, emotion=Emotion.HAPPY, engagement=0.5
    ),
    ServiceStatus(robot="r1", step=3, service="audio", dropped={"k": 1}),
    StepRecord(
        robot="r1",
        algorithm="frac",
        step=1,
        state=1,
        category=0,
        action=ACTION.id,
        talk_seconds=None,
        distance_cm=None,
        emotion=None,
        score=0.0,
        next_state=1,
        reward=-5.0,
        forgot=False,
        degraded=True,
        time=1.0,
        degraded_sensors=("audio",),
    ),
    ControlCommand(robot="r1", command="marker", step=4, note="participant laughed", time=12.5, source="console"),
]


@pytest.mark.parametrize("message", GOOD, ids=lambda m: type(m).__name__)
def test_every_message_round_trips_by_its_type_and_through_the_union(message) -> None:
    payload = encode(message)
    assert decode_checked(payload, type(message)) == message
    assert decode_checked(payload, BusMessage) == message
    assert message.robot == "r1" and message.step >= 0


def _payload(**fields) -> bytes:
    return msgspec.msgpack.encode(fields)


@pytest.mark.parametrize(
    ("kind", "payload", "fault"),
    [
        (DistanceReading, _payload(type="distance", robot="r", step=1, cm=-1.0), ">= 0"),
        (TalkReading, _payload(type="talk", robot="r", step=1, seconds=math.nan), ">= 0"),
        (TalkReading, _payload(type="talk", robot="r", step=1, seconds=math.inf), "<= 86400"),
        (EmotionReading, _payload(type="emotion", robot="r", step=1, emotion="bored"), "Invalid enum value 'bored'"),
        (SenseRequest, _payload(type="sense", robot="r", step=1, sensor="smell", timeout=1.0), "Invalid enum value"),
        (TalkReading, _payload(type="talk", robot="r", step=-1, seconds=3.0), ">= 0"),
        (TalkReading, _payload(type="talk", robot="r/x", step=1, seconds=3.0), "matching regex"),
        (TalkReading, _payload(type="distance", robot="r", step=1, cm=3.0), "Invalid value 'distance'"),
        (TalkReading, b"\xc1", "invalid"),
        (TalkReading, b"", "truncated"),
        (StepRecord, encode(msgspec.structs.replace(GOOD[-2], score=math.nan)), "score is nan"),
    ],
    ids=[
        "negative-distance",
        "nan-talk",
        "inf-talk",
        "unknown-emotion",
        "unknown-sensor",
        "negative-step",
        "bad-robot-id",
        "wrong-type",
        "not-msgpack",
        "empty",
        "nan-score",
    ],
)
def test_bad_payloads_raise_bad_payload_naming_the_fault(kind, payload, fault) -> None:
    with pytest.raises(BadPayload) as error:
        decode_checked(payload, kind)
    assert fault.lower() in str(error.value).lower()


def test_counters_count_every_drop_but_warn_once_per_interval(caplog) -> None:
    counters = Counters()
    with caplog.at_level(logging.WARNING, logger="protocol.bus"):
        for _ in range(5):
            counters.drop("manami/r/audio/talk", "not msgpack")
        counters.drop("manami/r/range/distance", "negative")
    assert counters.snapshot()[1] == {"manami/r/audio/talk": 5, "manami/r/range/distance": 1}
    assert [r.getMessage() for r in caplog.records] == [
        "dropped a bad payload on manami/r/audio/talk: not msgpack",
        "dropped a bad payload on manami/r/range/distance: negative",
    ]


def test_every_key_is_robot_then_its_publisher() -> None:
    made = [
        keys.action("r1"),
        keys.sense("r1", "talk"),
        keys.step("r1"),
        keys.response("r1"),
        *(keys.reading("r1", s) for s in ("talk", "distance", "emotion")),
        *(keys.done("r1", s) for s in keys.ACTUATOR_SERVICES),
        *(keys.alive("r1", s) for s in keys.PUBLISHERS),
        *(keys.status("r1", s) for s in keys.PUBLISHERS),
    ]
    for key in made:
        assert keys.robot_of_key(key) == "r1"
        assert keys.service_of_key(key) in keys.PUBLISHERS
    assert keys.reading("r1", "distance") == "manami/r1/range/distance"
    assert keys.sense("r1", "emotion") == "manami/r1/learner/sense/emotion"
    assert keys.absolute("r1", "learner/step") == "manami/r1/learner/step"
    assert keys.control("r1") == "manami/r1/control/command"
    assert keys.absolute("r1", "manami/r2/**") == "manami/r2/**"


def test_zenoh_config_is_explicit_with_multicast_off() -> None:
    config = zenoh_config(BusSettings(connect=("tcp/127.0.0.1:7447",)))
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert config.get_json("connect/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert config.get_json("listen/endpoints") == '["tcp/127.0.0.1:0"]'
    assert config.get_json("mode") == '"peer"'  # auto: the router is on this machine
    retry = json.loads(config.get_json("connect/retry"))
    assert retry == {"period_init_ms": 250, "period_max_ms": 500, "period_increase_factor": 1.5}
    assert config.get_json("transport/link/tx/lease") == "3000"


@pytest.mark.parametrize(
    ("settings", "qos"), [({}, "false"), ({"qos": True}, "true"), ({"qos": True, "lowlatency": True}, "false")]
)
def test_zenohs_qos_queues_are_off_unless_asked_for(settings: dict[str, bool], qos: str) -> None:
    assert zenoh_config(BusSettings(**settings)).get_json("transport/unicast/qos/enabled") == qos


@pytest.mark.parametrize(
    ("connect", "mode"),
    [
        ((), "peer"),
        (("tcp/127.0.0.1:7447",), "peer"),
        (("tcp/localhost:7447",), "peer"),
        (("tcp/192.168.1.20:7447",), "client"),
        (("tcp/127.0.0.1:7447", "tcp/10.0.0.1:7447"), "client"),
    ],
)
def test_auto_mode_is_a_peer_beside_the_router_and_a_client_away_from_it(connect, mode) -> None:
    assert resolved_mode(BusSettings(connect=connect)) == mode
    assert resolved_mode(BusSettings(mode="peer", connect=connect)) == "peer"
