"""Closing one interaction step: score, S_{t+1}, reward, learn, and the step record.

Shared by the offline session and the learner service, so both follow the same rules.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import msgspec

from protocol.messages import Emotion, Marker, StepRecord
from protocol.sensors import SENSORS, SensorTable
from services.learner.algorithms import Choice, Learner
from services.learner.scoring import reward_for, state_from_score


def settle_step(
    learner: Learner,
    choice: Choice,
    talk_seconds: float | None,
    distance_cm: float | None,
    emotion: Emotion | None,
    robot: str = "manami",
    degraded_sensors: Iterable[str] = (),
    clock: Callable[[], float] = time.time,
    missing_actuators: Iterable[str] = (),
    markers: Iterable[Marker] = (),
    not_sensed: Iterable[str] = (),
) -> StepRecord:
    """``settle_readings`` for the paper's three sensors."""
    return settle_readings(
        learner,
        choice,
        {"talk": talk_seconds, "distance": distance_cm, "emotion": emotion},
        robot=robot,
        degraded_sensors=degraded_sensors,
        clock=clock,
        missing_actuators=missing_actuators,
        markers=markers,
        not_sensed=not_sensed,
    )


def settle_readings(
    learner: Learner,
    choice: Choice,
    values: Mapping[str, Any],
    robot: str = "manami",
    degraded_sensors: Iterable[str] = (),
    clock: Callable[[], float] = time.time,
    missing_actuators: Iterable[str] = (),
    sensors: SensorTable = SENSORS,
    markers: Iterable[Marker] = (),
    not_sensed: Iterable[str] = (),
) -> StepRecord:
    """Score the readings (``values``: sensor -> value; ``None`` or absent: the sensor missed its
    deadline), learn, and describe the step.

    ``missing_actuators``: the services that did not perform the action (recorded, not scored).
    A sensor with no record field of its own goes into the record's ``readings``. ``not_sensed``:
    the sensors the session does not ask (no consent), absent from ``values``: their neutral term,
    named in the record's ``not_sensed`` (left unset when none is).
    """
    state = learner.state
    skipped = tuple(not_sensed)
    if any(values.get(name) is not None for name in skipped):
        raise ValueError(f"a reading of a sensor not sensed ({', '.join(skipped)}) cannot be scored")
    score = sensors.score(values)
    next_state = state_from_score(score)
    reward = reward_for(next_state, learner.params.rewards)
    outcome = learner.learn(state, choice, reward, next_state)
    missing = tuple(degraded_sensors)
    own = {spec.record_field: values.get(spec.name) for spec in sensors if spec.record_field}
    extra = {spec.name: values.get(spec.name) for spec in sensors if not spec.record_field}
    return StepRecord(
        robot=robot,
        algorithm=learner.algorithm,
        step=outcome.step,
        state=state,
        category=choice.category,
        action=choice.action,
        talk_seconds=own.get("talk_seconds"),
        distance_cm=own.get("distance_cm"),
        emotion=own.get("emotion"),
        score=float(score),
        next_state=next_state,
        reward=reward,
        forgot=outcome.forgot,
        degraded=bool(missing),
        time=clock(),
        degraded_sensors=missing,
        missing_actuators=tuple(missing_actuators),
        readings=extra,
        markers=tuple(markers),
        not_sensed=skipped if skipped else msgspec.UNSET,
    )
