"""The learner's settings (config section ``[learner]``): composed into the robot's Config by
services/config.py, read by the learner alone. Pure: no bus, no other service."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from protocol.messages import Sensor
from protocol.sensors import SENSORS
from protocol.services import PUBLISHERS, STEP_SERVICES
from services.learner.params import LearnerParams
from services.learner.presence import Presence
from services.learner.registry import check_algorithm

_Seconds = Annotated[float, msgspec.Meta(ge=0)]
_Positive = Annotated[float, msgspec.Meta(gt=0)]

#: the services the learner may wait for (every publisher but itself)
WAITABLE: tuple[str, ...] = tuple(s for s in PUBLISHERS if s != "learner")


class Deadlines(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    actuators: _Positive = 30.0
    talk: _Positive = SENSORS["talk"].deadline
    distance: _Positive = SENSORS["distance"].deadline
    emotion: _Positive = SENSORS["emotion"].deadline
    grace: _Seconds = 0.5

    def sensor(self, sensor: str, default: float | None = None) -> float:
        """The timeout a sensor is given (its reading's deadline is that plus ``grace``); a sensor
        with no field here (one added to the sensor table) gets ``default``, its table deadline."""
        value = getattr(self, sensor, default)
        if value is None:
            raise KeyError(f"no deadline for sensor {sensor!r}")
        return float(value)


class LearnerSettings(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    algorithm: str = "frac"  # a name in services/learner/registry.py
    seed: int | None = 0
    steps: Annotated[int, msgspec.Meta(ge=0)] = 0
    duration: _Seconds = 0.0
    data: str = "data/robot"
    durable: bool = True
    #: the learner state is saved at most once in this many seconds (0: every step) and when the
    #: learner stops; the step log, written every step, is the truth a restart replays onto it
    checkpoint_seconds: _Seconds = 1.0
    #: one robot's learner waits this long after a step's end; a host of several robots begins a step
    #: this long after the last one began (at once when it took longer): bench.scale's paced rate
    step_interval: _Seconds = 0.0
    startup_timeout: _Seconds = 10.0
    wait_for: tuple[str, ...] = STEP_SERVICES
    quiet: bool = False
    deadlines: Deadlines = Deadlines()
    params: LearnerParams = LearnerParams()
    #: a checkpoint made with another seed or other params: "check" refuses it, "override" resumes with its own
    resume: Literal["check", "override"] = "check"
    discover: bool = False  # the learner host: a session for every robot whose services it sees
    forget_after: _Positive = 60.0  # with discover: end a session this long after its robot's services went
    #: liveliness tokens the first step waits for with no time limit ("avatar": an avatar page is open)
    begin_with: tuple[Literal["avatar"], ...] = ()
    #: nobody there (services/learner/presence.py): this many steps in a row with no face, nothing in
    #: range and no talk (0: never); a distance at or beyond ``away_beyond_cm`` is nothing in range
    away_after: Annotated[int, msgspec.Meta(ge=0)] = 3
    away_beyond_cm: _Positive = 400.0

    def presence(self) -> Presence:
        """The rule that finds nobody there, from these settings."""
        return Presence(self.away_after, self.away_beyond_cm)

    #: sensors not asked at all (the participant did not consent; `manami up --consent` sets it): their
    #: term is 0, the step names them in ``not_sensed`` and is not degraded
    not_sensed: tuple[Sensor, ...] = ()

    def __post_init__(self) -> None:
        check_algorithm(self.algorithm, "learner.algorithm")
        unknown = [s for s in self.wait_for if s not in WAITABLE]
        if unknown:
            raise ValueError(f"wait_for: unknown services {unknown}; expected some of {list(WAITABLE)}")
