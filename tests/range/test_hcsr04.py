"""The HC-SR04 back-end on gpiozero's own mock pins: a ``MockTriggerPin`` answers each ping with an
echo pulse as long as sound takes to go to the person and back (2 d / 343.26 m/s).

gpiozero's mock stamps each edge with the time its thread got to drive it, so on a busy machine a
late wake-up lengthens the pulse (30 cm read as 35 or 80 cm). A real sensor's edges are stamped
by the GPIO driver when they happen; ``ExactTriggerPin`` does the same: its echo's falling edge is
stamped ``echo_time`` after the rising one, however late its thread runs.
"""

import threading
import time

import pytest
from gpiozero.pins.mock import MockFactory, MockPin, MockTriggerPin

from services.common.options import OptionError, read_options
from services.learner.scoring import distance_score
from services.range.backends.hardware import HCSR04Sensor, HCSR04Options

SPEED_OF_SOUND = 343.26  # m/s, gpiozero's figure
ECHO, TRIGGER = 24, 23


def echo_time(cm: float) -> float:
    return 2 * cm / 100 / SPEED_OF_SOUND


@pytest.fixture
def factory():
    factory = MockFactory()
    yield factory
    factory.reset()


class StampedEchoPin(MockPin):
    """gpiozero's mock input pin, whose next edge can carry the time it happened (``stamp``)."""

    stamp: float | None = None

    def _change_state(self, value: bool) -> bool:
        changed = super()._change_state(value)
        if changed and self.stamp is not None:
            self._last_change, self.stamp = self.stamp, None
        return changed


class ExactTriggerPin(MockTriggerPin):
    """``MockTriggerPin`` whose echo pulse lasts exactly ``echo_time`` by its edges' stamps; each
    ping is counted in ``pings`` (a condition, so a test can wait for the next one)."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)
        self.pings = 0
        self.pinged = threading.Condition()

    def _echo(self) -> None:
        echo, width = self.echo_pin, self.echo_time
        time.sleep(0.001)
        echo.drive_high()
        risen = echo._last_change
        time.sleep(width)
        if isinstance(echo, StampedEchoPin):
            echo.stamp = risen + width
        echo.drive_low()
        with self.pinged:
            self.pings += 1
            self.pinged.notify_all()

    def wait_for_pings(self, count: int, timeout: float = 10.0) -> None:
        """Wait until ``count`` more pings have had their echo (or ended without one)."""
        with self.pinged:
            target = self.pings + count
            assert self.pinged.wait_for(lambda: self.pings >= target, timeout), f"{count} pings in {timeout} s"


def person_at(factory: MockFactory, cm: float) -> ExactTriggerPin:
    return factory.pin(
        TRIGGER,
        pin_class=ExactTriggerPin,
        echo_pin=factory.pin(ECHO, pin_class=StampedEchoPin),
        echo_time=echo_time(cm),
    )


@pytest.mark.parametrize(("cm", "score"), [(12.0, 2), (30.0, 1), (70.0, 0), (180.0, -2)])
def test_distance_bands(factory, cm, score):
    person_at(factory, cm)
    with HCSR04Sensor(
        HCSR04Options(echo_pin=ECHO, trigger_pin=TRIGGER, sample_wait=0.01), pin_factory=factory
    ) as sensor:
        measured = sensor.distance_cm(step=1, timeout=2.0)
    assert measured == pytest.approx(cm, abs=4.0)
    assert distance_score(measured) == score


def test_the_sensor_names_itself_for_the_session_summary() -> None:
    sensor = HCSR04Sensor(
        HCSR04Options(echo_pin=ECHO, trigger_pin=TRIGGER, readings=7, min_readings=3)
    )  # not entered: no pins
    assert sensor.describe() == "HC-SR04 ultrasonic (echo 24, trigger 23): the median of up to 7 echoes, at least 3"


def test_farther_than_the_maximum_reads_as_the_maximum(factory):
    person_at(factory, 150.0)
    with HCSR04Sensor(
        HCSR04Options(echo_pin=ECHO, trigger_pin=TRIGGER, max_distance_cm=100, sample_wait=0.01), pin_factory=factory
    ) as sensor:
        assert sensor.distance_cm(step=1, timeout=2.0) == 100.0


def test_no_echo_gives_none_by_the_timeout(factory):
    factory.pin(TRIGGER)  # nothing answers the ping
    factory.pin(ECHO)
    with HCSR04Sensor(
        HCSR04Options(echo_pin=ECHO, trigger_pin=TRIGGER, sample_wait=0.01), pin_factory=factory
    ) as sensor:
        start = time.monotonic()
        assert sensor.distance_cm(step=1, timeout=0.5) is None
        waited = time.monotonic() - start
        assert sensor.no_echo_count >= 1
    assert 0.5 <= waited < 1.5


def test_old_readings_are_not_reported_after_echoes_stop(factory):
    trigger = person_at(factory, 30.0)
    with HCSR04Sensor(
        HCSR04Options(echo_pin=ECHO, trigger_pin=TRIGGER, sample_wait=0.01), pin_factory=factory
    ) as sensor:
        assert sensor.distance_cm(step=1, timeout=2.0) == pytest.approx(30.0, abs=4.0)
        echo = trigger.echo_pin
        trigger.echo_pin = factory.pin(25)  # the echo now goes elsewhere: our echo pin stays low
        trigger.wait_for_pings(2)  # a ping under way when it changed has ended
        assert sensor.distance_cm(step=2, timeout=0.5) is None
        trigger.echo_pin = echo
        assert sensor.distance_cm(step=3, timeout=2.0) == pytest.approx(30.0, abs=4.0)


def test_a_step_sees_only_readings_made_after_it_asked(factory):
    trigger = person_at(factory, 30.0)
    with HCSR04Sensor(
        HCSR04Options(echo_pin=ECHO, trigger_pin=TRIGGER, sample_wait=0.01), pin_factory=factory
    ) as sensor:
        assert sensor.distance_cm(step=1, timeout=2.0) == pytest.approx(30.0, abs=4.0)
        trigger.echo_time = echo_time(70.0)  # the person stepped back
        assert sensor.distance_cm(step=2, timeout=2.0) == pytest.approx(70.0, abs=4.0)


def test_reading_before_entering_is_an_error():
    with pytest.raises(RuntimeError, match="not open"):
        HCSR04Sensor(HCSR04Options()).distance_cm(step=1, timeout=0.1)


@pytest.mark.parametrize(
    ("options", "option"),
    [
        ({"echo_pin": 5, "trigger_pin": 5}, "echo_pin"),
        ({"echo_pin": -1}, "echo_pin"),
        ({"readings": 0}, "readings"),
        ({"readings": 3, "min_readings": 4}, "min_readings"),
        ({"max_distance_cm": 0}, "max_distance_cm"),
        ({"sample_wait": "fast"}, "sample_wait"),
    ],
)
def test_bad_options_are_named(options, option):
    with pytest.raises(OptionError, match=option):
        HCSR04Sensor(read_options("range", HCSR04Options, options))
