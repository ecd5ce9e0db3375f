"""The interaction cycle as a pure state machine: typed events in, messages out, no bus."""

from __future__ import annotations

import pytest

from protocol.messages import (
    ActionCommand,
    ActuatorDone,
    ControlCommand,
    DistanceReading,
    Emotion,
    EmotionReading,
    Marker,
    SenseRequest,
    StepRecord,
    TalkReading,
)
from protocol.steplog import describe_step
from services.learner.settings import Deadlines
from services.learner.algorithms import FracQLearning
from services.learner.cycle import InteractionCycle, Liveliness, Phase, robot_away, waiting_to_begin
from services.learner.replay import replay

ALL = {"audio", "range", "vision", "motion", "voice"}
DEADLINES = Deadlines(actuators=5.0, talk=60.0, distance=2.0, emotion=10.0, grace=0.5)


def make(alive: set[str] | None = None) -> InteractionCycle:
    return InteractionCycle(
        FracQLearning(seed=3), "r1", DEADLINES, set(ALL if alive is None else alive), clock=lambda: 100.0
    )


def readings(step: int, talk=9.0, cm=35.0, emotion=Emotion.HAPPY):
    return (
        TalkReading(robot="r1", step=step, seconds=talk),
        DistanceReading(robot="r1", step=step, cm=cm),
        EmotionReading(robot="r1", step=step, emotion=emotion),
    )


def test_one_step_in_the_papers_order() -> None:
    cycle = make()
    out = cycle.begin(0.0)
    assert len(out) == 1 and isinstance(out[0], ActionCommand) and out[0].step == 1
    assert cycle.phase is Phase.ACTING and cycle.deadline == 5.0
    assert cycle.handle(ActuatorDone(robot="r1", step=1, service="voice"), 0.1) == []
    (talk,) = cycle.handle(ActuatorDone(robot="r1", step=1, service="motion"), 0.2)
    assert talk == SenseRequest(robot="r1", step=1, sensor="talk", timeout=60.0)
    assert cycle.deadline == pytest.approx(60.7)
    talk_reading, distance_reading, emotion_reading = readings(1)
    (distance,) = cycle.handle(talk_reading, 1.0)
    assert distance.sensor == "distance" and cycle.deadline == pytest.approx(3.5)
    (emotion,) = cycle.handle(distance_reading, 1.1)
    assert emotion.sensor == "emotion"
    (record,) = cycle.handle(emotion_reading, 1.2)
    assert isinstance(record, StepRecord) and cycle.phase is Phase.DONE and cycle.finished == record
    # 9 s talk +1, 35 cm +1, happy +2: s = 4, S' = 3, r = +10
    assert (record.step, record.state, record.score, record.next_state, record.reward) == (1, 1, 4.0, 3, 10.0)
    assert not record.degraded and record.missing_actuators == () and record.time == 100.0
    assert cycle.learner.q[1][record.category] == pytest.approx(9.0)
    assert isinstance(cycle.begin(2.0)[0], ActionCommand) and cycle.step == 2


def test_services_that_are_not_alive_are_not_waited_for() -> None:
    cycle = make(alive={"audio"})
    out = cycle.begin(0.0)
    assert [type(m) for m in out] == [ActionCommand, SenseRequest]  # no motion, no voice: straight to talk
    (record,) = cycle.handle(readings(1)[0], 0.1)
    assert record.degraded_sensors == ("range", "vision")
    assert record.missing_actuators == ("motion", "voice")
    assert record.talk_seconds == 9.0 and record.distance_cm is None and record.emotion is None
    assert record.score == 1.0


def test_missed_deadlines_give_neutral_terms_and_a_degraded_step() -> None:
    cycle = make()
    cycle.begin(0.0)
    assert cycle.expire(4.9) == []
    (talk,) = cycle.expire(5.0)  # motion and voice never reported
    assert talk.sensor == "talk"
    (distance,) = cycle.expire(65.5)
    (emotion,) = cycle.handle(readings(1)[1], 66.0)
    (record,) = cycle.expire(76.6)
    assert record.missing_actuators == ("motion", "voice")
    assert record.degraded_sensors == ("audio", "vision")
    assert record.distance_cm == 35.0 and record.score == 1.0


def test_a_service_that_dies_while_waited_for_ends_the_wait_at_once() -> None:
    cycle = make()
    cycle.begin(0.0)
    assert cycle.handle(Liveliness("voice", up=False), 0.1) == []
    (talk,) = cycle.handle(Liveliness("motion", up=False), 0.2)
    (distance,) = cycle.handle(Liveliness("audio", up=False), 0.3)
    assert distance.sensor == "distance"
    assert cycle.handle(Liveliness("vision", up=False), 0.4) == []  # not waited for yet: nothing to end
    cycle.alive.discard("vision")
    (record,) = cycle.handle(readings(1)[1], 0.5)  # vision is gone: not asked
    assert record.degraded_sensors == ("audio", "vision") and record.missing_actuators == ("voice", "motion")


def test_no_reading_and_failed_actions_are_degraded_too() -> None:
    cycle = make()
    cycle.begin(0.0)
    cycle.handle(ActuatorDone(robot="r1", step=1, service="motion", ok=False, error="servo stuck"), 0.1)
    cycle.handle(ActuatorDone(robot="r1", step=1, service="voice"), 0.1)
    cycle.handle(TalkReading(robot="r1", step=1, seconds=None), 0.2)
    cycle.handle(readings(1)[1], 0.3)
    (record,) = cycle.handle(EmotionReading(robot="r1", step=1, emotion=None), 0.4)
    assert record.missing_actuators == ("motion",) and record.degraded_sensors == ("audio", "vision")


def test_readings_sent_before_they_are_asked_for_are_used_without_asking() -> None:
    cycle = make(alive={"audio", "range", "vision"})
    for step in (1, 2):
        for reading in readings(step, talk=3.0 * step):
            assert cycle.handle(reading, 0.0) == []
    out = cycle.begin(0.0)
    assert [type(m) for m in out] == [ActionCommand, StepRecord]
    assert out[1].talk_seconds == 3.0
    out = cycle.begin(0.1)
    assert out[1].talk_seconds == 6.0 and out[1].step == 2


def test_stale_and_duplicate_messages_are_ignored_and_counted() -> None:
    cycle = make(alive={"audio", "range", "vision"})
    out = cycle.begin(0.0)
    assert out[-1].sensor == "talk"
    first = readings(1)
    cycle.handle(first[0], 0.1)
    assert cycle.handle(first[0], 0.2) == []  # the same talk reading again
    cycle.handle(first[1], 0.3)
    cycle.handle(first[2], 0.4)
    cycle.begin(0.5)
    assert (
        cycle.handle(first[1], 0.6) == []
        and cycle.handle(ActuatorDone(robot="r1", step=1, service="motion"), 0.6) == []
    )
    assert cycle.stale == 3
    with pytest.raises(RuntimeError, match="still sensing"):
        cycle.begin(0.7)


@pytest.mark.parametrize(
    ("alive", "expected", "away"),
    [
        (ALL, ALL, None),
        (ALL - {"range"}, ALL, None),  # one sensor away: degraded steps, not a pause
        (ALL - {"motion"}, ALL, None),
        (set(), ALL, "no actuator is alive (motion, voice)"),  # the robot unreachable
        ({"audio", "range", "vision"}, ALL, "no actuator is alive (motion, voice)"),
        ({"motion", "voice"}, ALL, "no sensor is alive (audio, range, vision)"),
        ({"audio", "range", "vision"}, {"audio", "range", "vision"}, None),  # inject stands in for sensors only
        ({"motion", "vision"}, {"audio", "range", "motion"}, "no sensor is alive (audio, range)"),
        (set(), set(), None),
    ],
)
def test_the_learner_waits_only_while_no_actuator_or_no_sensor_is_alive(alive, expected, away) -> None:
    assert robot_away(alive, expected) == away


@pytest.mark.parametrize("phase", ["acting", "sensing"])
def test_a_step_the_robot_went_away_in_is_undone_and_taken_again(phase) -> None:
    cycle = make()
    first = cycle.begin(0.0)[0]
    if phase == "sensing":
        for actuator in ("motion", "voice"):
            cycle.handle(ActuatorDone(robot="r1", step=1, service=actuator), 0.1)
        cycle.handle(readings(1)[0], 0.2)  # the talk reading came; distance is being waited for
    cycle.alive.clear()  # the link is cut: every token goes
    assert cycle.handle(Liveliness("range", up=False), 0.3) == []
    assert cycle.phase is Phase.IDLE and cycle.finished is None and cycle.abandoned == 1
    assert cycle.learner.step == 0 and not cycle.learner.q.any()  # nothing learned
    cycle.alive.update(ALL)
    again = cycle.begin(5.0)[0]
    assert (again.step, again.action, again.category) == (first.step, first.action, first.category)


def test_the_robot_away_between_steps_is_the_away_phase() -> None:
    alive = set(ALL)
    cycle = InteractionCycle(FracQLearning(seed=3), "r1", DEADLINES, alive, clock=lambda: 100.0)
    assert cycle.wait_if_away() is None and cycle.phase is Phase.IDLE
    alive -= {"audio", "range", "vision"}
    assert cycle.wait_if_away() == "no sensor is alive (audio, range, vision)"
    assert cycle.phase is Phase.AWAY and cycle.away is not None
    with pytest.raises(RuntimeError, match="away"):
        cycle.begin(0.0)
    assert cycle.handle(readings(1)[0], 0.1) == []  # an early reading is kept for its step meanwhile
    assert cycle.expire(1.0) == [] and cycle.phase is Phase.AWAY  # still away: looked again, no change
    alive.add("range")
    assert cycle.handle(Liveliness("range", True), 2.0) == [] and cycle.phase is Phase.IDLE and cycle.away is None
    action = cycle.begin(3.0)[0]
    assert action.step == 1
    cycle.handle(ActuatorDone(robot="r1", step=1, service="motion"), 3.1)
    (distance,) = cycle.handle(ActuatorDone(robot="r1", step=1, service="voice"), 3.2)
    assert distance.sensor == "distance"  # talk was taken from the early reading; audio is still away
    (record,) = cycle.handle(readings(1)[1], 3.3)  # vision is away: its neutral term
    assert (record.talk_seconds, record.distance_cm, record.degraded_sensors) == (9.0, 35.0, ("vision",))


@pytest.mark.parametrize(
    ("alive", "away"),
    [
        (ALL | {"avatar"}, None),
        (ALL, "the avatar page is closed"),  # the browser body's services run, nobody is there
        (set(), "the avatar page is closed"),
    ],
)
def test_with_an_avatar_page_needed_the_learner_waits_while_it_is_closed(alive, away) -> None:
    assert robot_away(alive, ALL, needed=("avatar",)) == away


@pytest.mark.parametrize("phase", ["acting", "sensing"])
def test_the_avatar_page_closed_is_no_step_learned_and_its_return_goes_on(phase) -> None:
    """The browser body's page closed (its token gone): the cycle waits in its AWAY phase, a step under
    way is undone, not learned as -5 from an empty room; the page back, the same step is taken."""
    alive = ALL | {"avatar"}
    cycle = InteractionCycle(FracQLearning(seed=3), "r1", DEADLINES, alive, clock=lambda: 100.0, needed=("avatar",))
    first = cycle.begin(0.0)[0]
    if phase == "sensing":
        for actuator in ("motion", "voice"):
            cycle.handle(ActuatorDone(robot="r1", step=1, service=actuator), 0.1)
        cycle.handle(readings(1)[0], 0.2)
    alive.discard("avatar")
    assert cycle.handle(Liveliness("avatar", up=False), 0.3) == []
    assert cycle.phase is Phase.IDLE and cycle.finished is None
    assert cycle.learner.step == 0 and not cycle.learner.q.any()  # nothing learned
    assert cycle.wait_if_away() == "the avatar page is closed" and cycle.phase is Phase.AWAY
    alive.add("avatar")
    assert cycle.handle(Liveliness("avatar", up=True), 5.0) == [] and cycle.phase is Phase.IDLE
    again = cycle.begin(5.0)[0]
    assert (again.step, again.action, again.category) == (first.step, first.action, first.category)


def test_the_away_phase_ends_on_expire_when_the_events_were_missed() -> None:
    alive = {"motion", "voice"}
    cycle = InteractionCycle(FracQLearning(seed=3), "r1", DEADLINES, alive)
    assert cycle.wait_if_away() is not None
    alive.add("vision")
    assert cycle.expire(0.0) == [] and cycle.phase is Phase.IDLE


def control(command: str, note: str = "", time: float = 0.0) -> ControlCommand:
    return ControlCommand(robot="r1", command=command, note=note, time=time, source="test")


def run_step(cycle: InteractionCycle, now: float, *between) -> StepRecord:
    """One whole step with every reading; ``between`` events are handed in while it is acting."""
    step = cycle.begin(now)[0].step
    for event in between:
        assert cycle.handle(event, now) == []
    for actuator in ("motion", "voice"):
        cycle.handle(ActuatorDone(robot="r1", step=step, service=actuator), now)
    out = []
    for reading in readings(step):
        out = cycle.handle(reading, now)
    (record,) = out
    return record


def test_pause_lets_the_step_under_way_complete_then_no_step_begins_until_resume() -> None:
    cycle = make()
    record = run_step(cycle, 0.0, control("pause"))  # paused mid-step: the step still completes
    assert record.step == 1 and not record.degraded and cycle.phase is Phase.DONE
    assert not cycle.may_begin
    with pytest.raises(RuntimeError, match="step 2 may not begin: the operator asked to pause"):
        cycle.begin(1.0)
    cycle.handle(control("resume"), 2.0)
    assert cycle.may_begin and run_step(cycle, 3.0).step == 2


def test_stop_completes_the_step_and_then_nothing_begins_even_after_resume() -> None:
    cycle = make()
    record = run_step(cycle, 0.0, control("stop"))
    assert record.step == 1 and cycle.stopping and not cycle.may_begin
    cycle.handle(control("resume"), 1.0)
    assert not cycle.may_begin and cycle.learner.step == 1


def test_a_marker_lands_in_the_step_under_way_or_in_the_next_and_replays() -> None:
    cycle = make()
    first = run_step(cycle, 0.0, control("marker", "she laughed", time=1234.5))
    assert first.markers == (Marker(time=1234.5, note="she laughed", source="test"),)
    cycle.handle(control("pause"), 1.0)
    cycle.handle(control("marker", "tea break"), 1.1)  # no time given: the learner's clock stamps it
    assert cycle.pending_markers == (Marker(time=100.0, note="tea break", source="test"),)
    cycle.handle(control("resume"), 2.0)
    second = run_step(cycle, 3.0)
    third = run_step(cycle, 4.0)
    assert [r.markers for r in (second, third)] == [(Marker(time=100.0, note="tea break", source="test"),), ()]
    assert cycle.pending_markers == ()
    # the log's markers are part of the record the learner's rules give again
    replayed = replay([first, second, third], FracQLearning(seed=3))
    assert (replayed.q.tolist(), replayed.rng.getstate()) == (cycle.learner.q.tolist(), cycle.learner.rng.getstate())
    assert "marker('she laughed')" in describe_step(first, cycle.catalogue.categories)


def test_rest_is_motions_control_and_leaves_the_learner_going() -> None:
    cycle = make()
    record = run_step(cycle, 0.0, control("rest"))
    assert cycle.may_begin and record.markers == () and not record.degraded


def test_a_marker_survives_a_step_the_robot_went_away_in() -> None:
    cycle = make()
    cycle.begin(0.0)
    cycle.handle(control("marker", "lost wifi"), 0.1)
    cycle.alive.clear()
    cycle.handle(Liveliness("motion", up=False), 0.2)
    assert cycle.phase is Phase.IDLE
    cycle.alive.update(ALL)
    assert [m.note for m in run_step(cycle, 1.0).markers] == ["lost wifi"]


@pytest.mark.parametrize(
    ("alive", "begin_with", "waiting"),
    [
        (ALL, (), None),
        (ALL, ("avatar",), "waiting for a browser: open the avatar page"),
        (ALL | {"avatar"}, ("avatar",), None),
        (set(), ("avatar",), "waiting for a browser: open the avatar page"),
    ],
)
def test_the_session_begins_only_once_its_begin_with_tokens_are_up(alive, begin_with, waiting) -> None:
    assert waiting_to_begin(alive, begin_with) == waiting
