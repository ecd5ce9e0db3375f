"""The HC-SR04 ultrasonic sensor on the robot's chest, through gpiozero's ``DistanceSensor``.

gpiozero's ``distance`` waits forever for its queue to fill when no echo ever comes, and keeps
returning the old median after echoes stop. So this back-end does not read ``distance``: it takes
each reading as gpiozero's own sampling thread makes it, with the time it was made, and answers a
request with the median of readings made after the request arrived.
"""

from __future__ import annotations

import logging
import statistics
import threading
import time
import warnings
from collections import deque
from types import TracebackType
from typing import Any, ClassVar

import msgspec

from services.common.options import BackendOptions, Count, OptionError, Pin, Positive, check_pin

log = logging.getLogger(__name__)


def _timestamped_sensor_class() -> type:
    from gpiozero import DistanceSensor
    from gpiozero.exc import DistanceSensorNoEcho

    class TimestampedDistanceSensor(DistanceSensor):  # type: ignore[misc]
        """gpiozero's sensor, handing each raw reading (or ``None``: no echo) to ``on_reading``."""

        def __init__(self, *args: Any, on_reading: Any, **kwargs: Any) -> None:
            self._on_reading = on_reading
            super().__init__(*args, **kwargs)

        def _read(self) -> float | None:
            try:
                value: float | None = super()._read()
            except DistanceSensorNoEcho:
                # raised instead of warned when warnings are errors; either way: no reading
                value = None
            self._on_reading(value)
            return value

    return TimestampedDistanceSensor


class HCSR04Options(BackendOptions, frozen=True):
    """The HC-SR04's options (``[range.options]``)."""

    #: GPIO (BCM) pin of ECHO (a number or a name), through a voltage divider to 3.3 V
    echo_pin: Pin = 24
    #: GPIO (BCM) pin of TRIG
    trigger_pin: Pin = 23
    #: echoes whose median is the answer
    readings: Count = 5
    #: fewest fresh echoes that still give an answer at the timeout
    min_readings: Count = 1
    #: farther is reported as this (the HC-SR04's range)
    max_distance_cm: Positive = 400.0
    #: seconds between pings (gpiozero's; echoes of one ping must die out)
    sample_wait: Positive = 0.06


class HCSR04Sensor:
    """Distance to the person in cm: the median of ``readings`` fresh echoes.

    Options (``[range.options]``): ``HCSR04Options``, each documented there.

    ``pin_factory`` (not an option): a gpiozero pin factory object (tests); default: gpiozero's choice.
    ``distance_cm`` returns ``None`` when fewer than ``min_readings`` echoes came by the timeout:
    an old value is never reported as fresh.
    """

    Options: ClassVar[type[msgspec.Struct]] = HCSR04Options

    def __init__(self, options: HCSR04Options, *, pin_factory: Any = None) -> None:
        owner = "range (hc-sr04)"
        echo_pin, trigger_pin = options.echo_pin, options.trigger_pin
        if echo_pin == trigger_pin:
            raise OptionError(f"{owner}: options 'echo_pin' and 'trigger_pin' are both {echo_pin!r}")
        for name, pin in (("echo_pin", echo_pin), ("trigger_pin", trigger_pin)):
            check_pin(owner, name, pin)
        self.echo_pin, self.trigger_pin = echo_pin, trigger_pin
        self.readings = readings = options.readings
        self.min_readings = options.min_readings
        if self.min_readings > self.readings:
            raise OptionError(
                f"{owner}: option 'min_readings' {self.min_readings} is more than 'readings' {self.readings}"
            )
        self.max_distance_m = options.max_distance_cm / 100.0
        self.sample_wait = options.sample_wait
        self.pin_factory = pin_factory
        self._sensor: Any = None
        self._changed = threading.Condition()
        # (time, fraction of max distance); readings older than the current request are ignored
        self._recent: deque[tuple[float, float]] = deque(maxlen=4 * readings)
        self.no_echo_count = 0
        self._cancelled = False

    def cancel(self) -> None:
        """End the reading in progress now, with what it has (from any thread): the service is stopping."""
        with self._changed:
            self._cancelled = True
            self._changed.notify_all()

    def describe(self) -> str:
        return (
            f"HC-SR04 ultrasonic (echo {self.echo_pin}, trigger {self.trigger_pin}): the median of up to"
            f" {self.readings} echoes, at least {self.min_readings}"
        )

    def _on_reading(self, value: float | None) -> None:
        with self._changed:
            if value is None:
                self.no_echo_count += 1
            else:
                self._recent.append((time.monotonic(), value))
            self._changed.notify_all()

    def __enter__(self) -> HCSR04Sensor:
        sensor_class = _timestamped_sensor_class()
        from gpiozero.exc import PWMSoftwareFallback

        with warnings.catch_warnings():
            # gpiozero advises pigpio for more precise timing; the median of fresh readings is enough here
            warnings.simplefilter("ignore", PWMSoftwareFallback)
            self._sensor = sensor_class(
                echo=self.echo_pin,
                trigger=self.trigger_pin,
                max_distance=self.max_distance_m,
                queue_len=1,
                partial=True,
                pin_factory=self.pin_factory,
                on_reading=self._on_reading,
            )
        # gpiozero fixes 0.06 s between pings in DistanceSensor's constructor; its sampling thread
        # reads the value each round, so it can be set here
        self._sensor._queue.sample_wait = self.sample_wait
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        if self._sensor is not None:
            self._sensor.close()
            self._sensor = None

    def distance_cm(self, step: int, timeout: float) -> float | None:
        if self._sensor is None:
            raise RuntimeError("range: the sensor is not open (use the back-end as a context manager)")
        asked = time.monotonic()
        deadline = asked + timeout
        with self._changed:
            while True:
                fresh = [value for made, value in self._recent if made > asked]
                remaining = deadline - time.monotonic()
                if len(fresh) >= self.readings or remaining <= 0 or self._cancelled:
                    break
                self._changed.wait(remaining)
        if len(fresh) < self.min_readings:
            log.warning(
                "range: step %d: %d echoes in %.2f s (%d pings unanswered)",
                step,
                len(fresh),
                timeout,
                self.no_echo_count,
            )
            return None
        return round(statistics.median(fresh[: self.readings]) * self.max_distance_m * 100.0, 1)
