"""Nobody there (services/learner/presence.py): the rule on hand-made readings, the cycle's path (the
step that finds nobody is undone, presence probes for step 0 with no action, the first one that sees
someone ends the wait), and the simulated participant, who is always there (the golden logs)."""

from __future__ import annotations

import random
from typing import Any

import pytest

from protocol.catalogue import load_catalogue
from protocol.messages import (
    ActionCommand,
    ActuatorDone,
    DistanceReading,
    Emotion,
    EmotionReading,
    SenseRequest,
    StepRecord,
    TalkReading,
)
from services.learner.algorithms import FracQLearning
from services.learner.cycle import PROBE_PAUSE, InteractionCycle, Liveliness, Phase
from services.learner.presence import Presence, shows_someone
from services.learner.settings import Deadlines, LearnerSettings
from services.participant.person import SimulatedPerson

ALL = {"audio", "range", "vision", "motion", "voice"}
DEADLINES = Deadlines(actuators=5.0, talk=60.0, distance=2.0, emotion=10.0, grace=0.5)
EMPTY = {"talk": 0.0, "distance": None, "emotion": Emotion.NO_FACE}  # an empty room's step


def values(talk: float | None = 0.0, cm: float | None = None, emotion: Emotion | None = Emotion.NO_FACE) -> dict:
    return {"talk": talk, "distance": cm, "emotion": emotion}


@pytest.mark.parametrize(
    ("sensor", "value", "someone"),
    [
        ("emotion", Emotion.HAPPY, True),
        ("emotion", Emotion.SAD, True),  # a sad face is someone there
        ("emotion", Emotion.NO_FACE, False),
        ("emotion", None, False),
        ("distance", 18.0, True),
        ("distance", 399.9, True),
        ("distance", 400.0, False),  # the HC-SR04 reports anything farther as 400 cm: nothing in range
        ("distance", None, False),  # no echo
        ("talk", 0.5, True),
        ("talk", 0.0, False),
        ("talk", None, False),
        ("heart_rate", 80.0, False),  # a sensor added to the table says nothing of presence
    ],
)
def test_a_reading_shows_someone_by_a_face_something_in_range_or_talk(sensor: str, value: Any, someone: bool) -> None:
    assert shows_someone(sensor, value) is someone


def test_three_empty_steps_in_a_row_are_nobody_there_and_one_with_someone_starts_the_count_over() -> None:
    presence = Presence(after=3)
    assert [presence.step(EMPTY), presence.step(EMPTY)] == [None, None] and presence.empty == 2
    assert presence.step(values(cm=400.0)) == "no face, nothing in range and no talk for 3 steps"
    presence.back()
    assert presence.empty == 0
    presence.step(EMPTY)
    presence.step(EMPTY)
    assert presence.step(values(cm=95.0)) is None and presence.empty == 0  # someone 95 cm away
    presence.step(EMPTY)
    assert presence.step(values(emotion=Emotion.ANGRY)) is None and presence.empty == 0  # a face
    presence.step(EMPTY)
    assert presence.step(values(talk=3.0)) is None and presence.empty == 0  # talk off camera


def test_a_step_in_which_no_sensor_gave_a_reading_is_nobody_there_at_once() -> None:
    presence = Presence(after=3)
    assert presence.step(values(talk=None, cm=None, emotion=None)) == "every sensor gave no reading"


def test_away_after_0_turns_the_rule_off() -> None:
    presence = Presence(after=0)
    assert all(presence.step(v) is None for v in [EMPTY] * 10 + [values(None, None, None)])


@pytest.mark.parametrize(("after", "beyond_cm"), [(-1, 400.0), (3, 0.0), (3, float("nan"))])
def test_a_bad_rule_is_refused(after: int, beyond_cm: float) -> None:
    with pytest.raises(ValueError, match="presence: after"):
        Presence(after, beyond_cm)


def test_the_rule_comes_from_the_learners_settings() -> None:
    presence = LearnerSettings(away_after=5, away_beyond_cm=200.0).presence()
    assert (presence.after, presence.beyond_cm) == (5, 200.0)
    assert (LearnerSettings().away_after, LearnerSettings().away_beyond_cm) == (3, 400.0)


# --- the cycle ----------------------------------------------------------------------------------
def make(after: int = 3) -> InteractionCycle:
    return InteractionCycle(
        FracQLearning(seed=3), "r1", DEADLINES, set(ALL), clock=lambda: 100.0, presence=Presence(after)
    )


def step(cycle: InteractionCycle, now: float, talk: float | None, cm: float | None, emotion: Emotion | None) -> Any:
    """Take one step answered at once; what its last reading returned."""
    (action,) = cycle.begin(now)
    assert isinstance(action, ActionCommand)
    n = action.step
    for service in ("motion", "voice"):
        cycle.handle(ActuatorDone(robot="r1", step=n, service=service), now)
    cycle.handle(TalkReading(robot="r1", step=n, seconds=talk), now)
    cycle.handle(DistanceReading(robot="r1", step=n, cm=cm), now)
    return cycle.handle(EmotionReading(robot="r1", step=n, emotion=emotion), now), action


def test_the_step_that_finds_nobody_there_is_undone_and_the_cycle_probes_until_a_face_is_seen() -> None:
    cycle = make(after=3)
    for n in (1, 2):  # an empty room's steps are learned until the rule says nobody is there
        (record,), _ = step(cycle, 10.0 * n, 0.0, None, Emotion.NO_FACE)
        assert isinstance(record, StepRecord) and (record.score, record.reward) == (0.0, -5.0)
    q = cycle.learner.q.copy()
    out, undone = step(cycle, 30.0, 0.0, 400.0, Emotion.NO_FACE)
    # step 3 is neither learned nor logged: no record, the learner still at step 2, its Q-table as it was
    assert out == [] and cycle.finished is None and cycle.learner.step == 2 and (cycle.learner.q == q).all()
    assert cycle.phase is Phase.AWAY and cycle.abandoned == 1
    why = "nobody is there (no face, nothing in range and no talk for 3 steps; step 3 is not learned)"
    assert cycle.away == why and cycle.wait_if_away() == why
    # a round of probes PROBE_PAUSE later: distance and emotion for step 0 (no step's), no action
    assert cycle.deadline == 30.0 + PROBE_PAUSE and cycle.expire(30.5) == []
    probes = cycle.expire(31.0)
    assert probes == [
        SenseRequest(robot="r1", step=0, sensor="distance", timeout=2.0),
        SenseRequest(robot="r1", step=0, sensor="emotion", timeout=10.0),
    ]
    assert cycle.deadline == 33.5  # the distance probe's deadline: 2 s + 0.5 s grace
    assert cycle.expire(32.0) == []  # no second round while one is under way
    assert cycle.handle(DistanceReading(robot="r1", step=0, cm=None), 32.0) == []  # no echo: nobody yet
    assert cycle.handle(EmotionReading(robot="r1", step=0, emotion=Emotion.NO_FACE), 33.0) == []
    assert cycle.phase is Phase.AWAY and cycle.deadline == 33.0 + PROBE_PAUSE
    second = cycle.expire(34.0)
    assert [p.sensor for p in second] == ["distance", "emotion"]
    assert cycle.expire(36.5) == [] and cycle.deadline == 44.5  # distance timed out: emotion's (34 + 10.5) left
    assert cycle.handle(EmotionReading(robot="r1", step=0, emotion=Emotion.SURPRISE), 37.0) == []
    assert cycle.phase is Phase.IDLE and cycle.away is None and cycle.back_with == "a face (surprise)"
    assert cycle.wait_if_away() is None and cycle.deadline is None
    # the same step 3 again, the same choice (the undone one's draw was given back)
    (record,), again = step(cycle, 40.0, 9.0, 35.0, Emotion.HAPPY)
    assert (again.step, again.category, again.action) == (undone.step, undone.category, undone.action)
    assert record.step == 3 and record.reward == 10.0 and cycle.presence.empty == 0
    # a late probe answer is stale, never a step's reading
    stale = cycle.stale
    assert cycle.handle(DistanceReading(robot="r1", step=0, cm=20.0), 41.0) == [] and cycle.stale == stale + 1


def test_something_in_range_ends_the_wait_and_a_step_with_no_reading_at_all_begins_it_at_once() -> None:
    cycle = make(after=3)
    step(cycle, 0.0, 9.0, 35.0, Emotion.HAPPY)
    out, _ = step(cycle, 10.0, None, None, None)  # every sensor gave no reading: at once
    assert out == [] and cycle.learner.step == 1
    assert cycle.away == "nobody is there (every sensor gave no reading; step 2 is not learned)"
    cycle.expire(11.0)
    cycle.handle(DistanceReading(robot="r1", step=0, cm=80.0), 11.5)
    assert cycle.phase is Phase.IDLE and cycle.back_with == "something in range (80 cm)"


def test_probes_wait_for_the_robot_and_ask_only_the_sensors_that_are_up() -> None:
    cycle = make(after=1)
    step(cycle, 0.0, 0.0, None, Emotion.NO_FACE)
    assert cycle.phase is Phase.AWAY
    for sensor in ("range", "vision"):  # every sensor that sees a person gone: no probe
        cycle.alive.discard(sensor)  # type: ignore[attr-defined]
    cycle.handle(Liveliness("range", up=False), 0.1)
    assert cycle.expire(5.0) == [] and cycle.phase is Phase.AWAY
    cycle.alive.add("vision")  # type: ignore[attr-defined]
    (probe,) = cycle.handle(Liveliness("vision", up=True), 6.0)  # its return brings a round at once
    assert probe == SenseRequest(robot="r1", step=0, sensor="emotion", timeout=10.0)
    # a reading for a real step while nobody is there is kept for its step, as ever
    assert cycle.handle(TalkReading(robot="r1", step=1, seconds=5.0), 6.5) == [] and cycle.phase is Phase.AWAY


def test_the_golden_cycle_script_never_finds_nobody_there() -> None:
    """tests/golden's scripted cycle runs with the default rule: its steps all have someone in them."""
    from tests.golden.test_golden import cycle_log

    entries = cycle_log("frac")
    assert not any(e.get("phase") == "away" and "nobody" in str(e) for e in entries)
    assert {o["step"] for e in entries for o in e.get("out", []) if o.get("type") == "step"} == set(range(1, 26))


def test_the_simulated_participant_is_always_there() -> None:
    """The offline sessions (and tests/golden's logs) and manami up's simulated robot never pause: the
    simulated person always stands in range (its far_cm, 120 cm, plus noise is far below 400 cm)."""
    catalogue = load_catalogue()
    for seed in range(10):
        person = SimulatedPerson(catalogue, seed=seed)
        presence = Presence()
        rng = random.Random(seed)
        for _ in range(300):
            response = person.respond(rng.choice(catalogue.actions).id)
            assert presence.step(values(response.talk_seconds, response.distance_cm, response.emotion)) is None


def test_a_robot_without_range_and_vision_learns_every_step_as_before() -> None:
    """Nobody could be seen coming back (no sensor that sees a person is expected): no pause."""
    cycle = InteractionCycle(
        FracQLearning(seed=3), "r1", DEADLINES, {"audio", "motion", "voice"}, expected=("audio", "motion", "voice")
    )
    cycle.begin(0.0)
    for service in ("motion", "voice"):
        cycle.handle(ActuatorDone(robot="r1", step=1, service=service), 0.1)
    (record,) = cycle.handle(TalkReading(robot="r1", step=1, seconds=None), 0.2)  # no reading at all
    assert isinstance(record, StepRecord) and record.degraded_sensors == ("audio", "range", "vision")
