"""Every sensor of a step, in one table: its service, its reading type, its score and neutral term.

The paper's order of sensing (talk, then distance, then emotion) is the table's order. The cycle's
order, the learner's subscriptions and sense requests, the keys (``protocol/keys.py``), the fuzzer's
keys and the config's deadlines come from here. The score functions are the paper's section 2.1.4
(docs/design.md): pure functions of the reading's value; a missing reading (``None``: no reading by
the deadline) gives the sensor's neutral term instead.

To add a sensor: its reading type in ``protocol/messages.py`` and a row here (docs/design.md, "How to
add a sensor"). A table with an extra row can also be given to the cycle alone
(``SensorTable.with_sensor``), as tests/learner/test_cycle_sensors.py does.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from protocol.messages import DistanceReading, Emotion, EmotionReading, Message, TalkReading

EMOTION_SCORES: dict[Emotion, int] = {
    Emotion.ANGRY: -2,
    Emotion.SAD: -2,
    Emotion.FEAR: -2,
    Emotion.DISGUST: -1,
    Emotion.NO_FACE: 0,
    Emotion.NEUTRAL: 1,
    Emotion.SURPRISE: 1,
    Emotion.HAPPY: 2,
}


def talk_score(talk_seconds: float | None) -> int:
    """L < 6 s: 0; 6 <= L <= 9: +1; L > 9: +2."""
    if talk_seconds is None:
        return 0
    if not talk_seconds >= 0.0:  # also catches NaN
        raise ValueError(f"talk_seconds {talk_seconds!r} is not a length of time >= 0")
    if talk_seconds < 6.0:
        return 0
    if talk_seconds <= 9.0:
        return 1
    return 2


def distance_score(distance_cm: float | None) -> int:
    """d > 100: -2; 40 <= d <= 100: 0; 20 < d < 40: +1; d <= 20: +2."""
    if distance_cm is None:
        return 0
    if not distance_cm >= 0.0:  # also catches NaN
        raise ValueError(f"distance_cm {distance_cm!r} is not a distance >= 0")
    if distance_cm > 100.0:
        return -2
    if distance_cm >= 40.0:
        return 0
    if distance_cm > 20.0:
        return 1
    return 2


def emotion_score(emotion: Emotion | str | None) -> int:
    if emotion is None:
        return 0
    try:
        return EMOTION_SCORES[Emotion(emotion)]
    except ValueError:
        raise ValueError(f"unknown emotion label {emotion!r}; expected one of {[e.value for e in Emotion]}") from None


class StepReading(Protocol):
    """What the cycle needs of any sensor's reading (each reading type of the table is one)."""

    @property
    def robot(self) -> str: ...

    @property
    def step(self) -> int: ...


@dataclass(frozen=True)
class SensorSpec:
    """One sensor. ``field``: the reading's attribute that holds the value (``None``: no reading).
    ``deadline``: its default timeout in seconds (config ``learner.deadlines.<name>``).
    ``record_field``: the StepRecord field it fills (``""``: the record's ``readings`` mapping)."""

    name: str
    service: str
    reading: type[Message]
    field: str
    score: Callable[[Any], int]
    neutral: int = 0
    deadline: float = 10.0
    record_field: str = ""

    def value(self, reading: StepReading) -> Any:
        """The value ``reading`` carries (``None``: no reading)."""
        return getattr(reading, self.field)

    def term(self, value: Any) -> int:
        """The sensor's term of the score: its neutral term for a missing reading."""
        return self.neutral if value is None else self.score(value)


class SensorTable:
    """Sensors in the order a step asks them."""

    def __init__(self, sensors: tuple[SensorSpec, ...]) -> None:
        self.sensors = sensors
        self.names: tuple[str, ...] = tuple(s.name for s in sensors)
        self.services: tuple[str, ...] = tuple(dict.fromkeys(s.service for s in sensors))
        self._by_name = {s.name: s for s in sensors}
        self._by_reading: dict[type, SensorSpec] = {s.reading: s for s in sensors}
        if len(self._by_name) != len(sensors) or len(self._by_reading) != len(sensors):
            raise ValueError(f"sensor names and reading types must be unique: {self.names}")

    def __iter__(self) -> Iterator[SensorSpec]:
        return iter(self.sensors)

    def __len__(self) -> int:
        return len(self.sensors)

    def __getitem__(self, name: str) -> SensorSpec:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"no sensor {name!r}; the sensors are {list(self.names)}") from None

    def of_reading(self, reading: StepReading) -> SensorSpec:
        """The sensor a reading answers for."""
        return self._by_reading[type(reading)]

    def with_sensor(self, spec: SensorSpec) -> SensorTable:
        """This table and one more sensor, asked last."""
        return SensorTable((*self.sensors, spec))

    def score(self, values: Mapping[str, Any]) -> int:
        """s, the sum of every sensor's term (a sensor missing from ``values``: its neutral term)."""
        return sum(spec.term(values.get(spec.name)) for spec in self.sensors)


SENSORS = SensorTable(
    (
        SensorSpec("talk", "audio", TalkReading, "seconds", talk_score, deadline=60.0, record_field="talk_seconds"),
        SensorSpec(
            "distance", "range", DistanceReading, "cm", distance_score, deadline=2.0, record_field="distance_cm"
        ),
        SensorSpec(
            "emotion", "vision", EmotionReading, "emotion", emotion_score, deadline=10.0, record_field="emotion"
        ),
    )
)
SENSOR_NAMES: tuple[str, ...] = SENSORS.names
#: the service that owns each sensor
SERVICE_OF_SENSOR: dict[str, str] = {s.name: s.service for s in SENSORS}
#: the message type each sensor answers with, and back
READING_OF_SENSOR: dict[str, type[Message]] = {s.name: s.reading for s in SENSORS}
SENSOR_OF_READING: dict[type[Message], str] = {s.reading: s.name for s in SENSORS}


def reading_value(reading: StepReading, sensors: SensorTable = SENSORS) -> Any:
    """The value a reading carries, whatever its sensor."""
    return sensors.of_reading(reading).value(reading)
