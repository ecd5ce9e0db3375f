"""A fourth sensor, added in this test alone: the cycle asks it, scores it and records it, and the
learner service and the launcher follow from the tables without an edit."""

from __future__ import annotations

from typing import Annotated

import msgspec
import pytest

from protocol import services
from protocol.messages import ActuatorDone, DistanceReading, Emotion, EmotionReading, Message, SenseRequest, TalkReading
from protocol.sensors import SENSORS, SensorSpec
from services.learner.algorithms import FracQLearning
from services.learner.cycle import Deadlines, InteractionCycle, Liveliness, Phase, robot_away
from services.learner.host import subscriptions


class TouchReading(Message, frozen=True, tag="touch"):
    """touch -> learner: how many times the person touched the robot's head."""

    robot: str
    step: int
    touches: Annotated[int, msgspec.Meta(ge=0)] | None = None


def touch_score(touches: int) -> int:
    """No touch: -1; one or two: +1; more: +3."""
    return -1 if touches == 0 else 1 if touches <= 2 else 3


TOUCH = SensorSpec("touch", "touch", TouchReading, "touches", touch_score, neutral=0, deadline=4.0)
WITH_TOUCH = SENSORS.with_sensor(TOUCH)
ALIVE = {"audio", "range", "vision", "touch", "motion", "voice"}


def stepped_to_touch(alive: set[str]) -> tuple[InteractionCycle, list]:
    cycle = InteractionCycle(
        FracQLearning(seed=3), "r1", Deadlines(grace=0.5), alive, clock=lambda: 7.0, sensors=WITH_TOUCH
    )
    cycle.begin(0.0)
    cycle.handle(ActuatorDone(robot="r1", step=1, service="motion"), 0.1)
    cycle.handle(ActuatorDone(robot="r1", step=1, service="voice"), 0.2)
    cycle.handle(TalkReading(robot="r1", step=1, seconds=3.0), 1.0)  # 0
    cycle.handle(DistanceReading(robot="r1", step=1, cm=50.0), 1.1)  # 0
    out = cycle.handle(EmotionReading(robot="r1", step=1, emotion=Emotion.NEUTRAL), 1.2)  # +1
    return cycle, out


@pytest.mark.parametrize(("touches", "score", "next_state"), [(3, 4.0, 3), (0, 0.0, 1), (None, 1.0, 2)])
def test_a_step_asks_scores_and_records_the_fourth_sensor(touches, score, next_state) -> None:
    cycle, (request,) = stepped_to_touch(set(ALIVE))
    assert isinstance(request, SenseRequest) and (request.sensor, request.timeout) == ("touch", 4.0)
    assert cycle.deadline == pytest.approx(1.2 + 4.5)
    (record,) = cycle.handle(TouchReading(robot="r1", step=1, touches=touches), 2.0)
    assert cycle.phase is Phase.DONE
    assert (record.score, record.next_state) == (score, next_state)
    assert record.readings == {"touch": touches}
    assert (record.talk_seconds, record.distance_cm, record.emotion) == (3.0, 50.0, Emotion.NEUTRAL)
    assert record.degraded_sensors == (() if touches is not None else ("touch",))
    # the record still decodes as a plain StepRecord with the new field (appended, with a default)
    assert msgspec.json.decode(msgspec.json.encode(record), type=type(record)) == record


def test_a_fourth_sensor_that_is_away_gives_its_neutral_term() -> None:
    cycle, (record,) = stepped_to_touch(ALIVE - {"touch"})
    assert record.degraded_sensors == ("touch",) and record.readings == {"touch": None} and record.score == 1.0


def test_the_robot_is_away_only_when_every_sensor_of_the_table_is() -> None:
    expected = (*WITH_TOUCH.services, "motion")
    assert robot_away({"touch", "motion"}, expected, WITH_TOUCH) is None
    assert robot_away({"motion"}, expected, WITH_TOUCH) == "no sensor is alive (audio, range, vision, touch)"


def test_a_step_goes_on_while_the_fourth_sensor_alone_is_alive() -> None:
    alive = set(ALIVE)
    cycle = InteractionCycle(FracQLearning(seed=3), "r1", Deadlines(grace=0.5), alive, sensors=WITH_TOUCH)
    cycle.begin(0.0)
    alive -= {"audio", "range", "vision"}
    assert cycle.handle(Liveliness("vision", up=False), 0.1) == []
    assert cycle.phase is Phase.ACTING and cycle.abandoned == 0  # touch still sees the answer
    alive.discard("touch")
    assert cycle.handle(Liveliness("touch", up=False), 0.2) == []
    assert cycle.phase is Phase.IDLE and cycle.abandoned == 1


def test_the_learner_subscribes_to_the_fourth_sensor_from_the_table() -> None:
    subscribed = dict(subscriptions("r1", WITH_TOUCH))
    assert subscribed["manami/r1/touch/touch"] is TouchReading
    assert subscribed["manami/r1/audio/talk"] is TalkReading and subscribed["manami/r1/voice/done"] is ActuatorDone
    assert len(subscribed) == 6


def test_the_launch_order_and_names_follow_the_service_table() -> None:
    table = (*services.SERVICES[:4], services.ServiceSpec("touch", "sensor", "services.touch"), *services.SERVICES[4:])
    assert services.names(table) == (
        "router",
        "audio",
        "range",
        "vision",
        "touch",
        "motion",
        "voice",
        "participant",
        "web",
        "learner",
    )
    assert services.names(table, "sensor") == (*services.SENSOR_SERVICES, "touch") == WITH_TOUCH.services
