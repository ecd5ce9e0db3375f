"""The sensor and service tables (protocol/sensors.py, protocol/services.py) and what is derived from them."""

from __future__ import annotations

import typing

import msgspec
import pytest

from protocol import keys, sensors, services
from protocol.messages import Actuator, DistanceReading, Emotion, EmotionReading, Sensor, TalkReading
from services.common.config import ConfigError
from services.config import Config, load_config
from services.learner.settings import Deadlines
from services.testing import ACTUATORS
from services.up.launcher import ORDER


def test_every_sensor_belongs_to_a_sensor_service() -> None:
    assert sensors.SENSORS.services == services.SENSOR_SERVICES == ("audio", "range", "vision")
    assert sensors.SENSOR_NAMES == ("talk", "distance", "emotion")  # the paper's order
    assert keys.reading("r1", "distance") == "manami/r1/range/distance"


def test_the_literals_of_the_sense_request_and_the_done_report_are_the_tables() -> None:
    assert typing.get_args(Actuator) == services.ACTUATOR_SERVICES == ACTUATORS == ("motion", "voice")
    assert typing.get_args(Sensor) == sensors.SENSOR_NAMES


@pytest.mark.parametrize(
    ("reading", "value", "term"),
    [
        (TalkReading(robot="r", step=1, seconds=9.0), 9.0, 1),
        (DistanceReading(robot="r", step=1, cm=101.0), 101.0, -2),
        (EmotionReading(robot="r", step=1, emotion=Emotion.FEAR), Emotion.FEAR, -2),
        (TalkReading(robot="r", step=1), None, 0),
    ],
)
def test_a_reading_gives_its_value_and_its_term(reading, value, term) -> None:
    spec = sensors.SENSORS.of_reading(reading)
    assert sensors.reading_value(reading) == value and spec.term(value) == term


def test_the_score_of_the_table_is_the_papers() -> None:
    # 6.5 s +1, 20 cm +2, disgust -1; a missing sensor adds its neutral 0
    assert sensors.SENSORS.score({"talk": 6.5, "distance": 20.0, "emotion": Emotion.DISGUST}) == 2
    assert sensors.SENSORS.score({"distance": 150.0}) == -2


def test_a_table_refuses_two_sensors_of_one_name() -> None:
    with pytest.raises(ValueError, match="unique"):
        sensors.SENSORS.with_sensor(sensors.SENSORS["talk"])
    with pytest.raises(KeyError, match="no sensor 'smell'"):
        sensors.SENSORS["smell"]


def test_the_config_has_a_section_and_a_deadline_for_each() -> None:
    config = Config()
    for name in services.names(services.SERVICES, "sensor", "actuator"):
        assert isinstance(getattr(config, name), msgspec.Struct), name
    for spec in sensors.SENSORS:
        assert Deadlines().sensor(spec.name) == spec.deadline
    assert Deadlines().sensor("touch", 3.0) == 3.0  # a sensor of an extended table: its table deadline
    assert ORDER == services.SERVICE_NAMES
    assert config.up.services == services.UP_SERVICES == tuple(s for s in ORDER if s != "web")  # web: --body browser
    assert config.learner.wait_for == ("audio", "range", "vision", "motion", "voice")


@pytest.mark.parametrize(
    ("field", "value", "named"),
    [
        ("up.services", ["router", "smell"], r"up: services: unknown services \['smell'\]"),
        ("learner.wait_for", ["learner"], r"learner: wait_for: unknown services \['learner'\]"),
    ],
)
def test_the_config_refuses_a_service_not_in_the_table(field, value, named) -> None:
    with pytest.raises(ConfigError, match=named) as caught:
        load_config(overrides={field: value}, environ={})
    assert "expected some of" in str(caught.value)


def test_the_publishers_of_the_keys_are_the_services_with_an_identity() -> None:
    """The services that own keys (their first segment) are those that show a certificate: the router's
    ACL (services/certs/acl.py, tests/protocol/test_dataflow.py) goes by both."""
    assert set(keys.PUBLISHERS) == {s.name for s in services.SERVICES if s.identity}


def test_every_service_module_exists() -> None:
    import importlib.util

    for spec in services.SERVICES:
        assert importlib.util.find_spec(f"{spec.module}.__main__") is not None, spec.module
    with pytest.raises(KeyError, match="no service 'smell'"):
        services.service("smell")
