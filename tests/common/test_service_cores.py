"""Each service's pure core, driven with its simulated back-end and typed events (no bus)."""

from __future__ import annotations

import threading
import time

import pytest

from protocol.catalogue import Motion, load_catalogue
from protocol.messages import ActionCommand, Emotion, ParticipantResponse, SenseRequest
from protocol.sensors import reading_value
from services.audio.backends import BACKENDS as AUDIO
from services.audio.core import AudioCore
from services.common.backends import BackendError
from services.config import load_config
from services.common.participant_feed import ParticipantFeed
from services.common.sensors import Arms, DistanceSensor, EmotionSensor, Speaker, TalkSensor
from services.common.service import make_backend
from services.motion.backends import BACKENDS as MOTION
from services.motion.backends.simulated import REMEMBERED, SimulatedArms, SimulatedArmsOptions
from services.motion.core import MotionCore
from services.participant.core import ParticipantCore
from services.participant.person import PersonParams
from services.range.backends import BACKENDS as RANGE
from services.range.core import RangeCore
from services.vision.backends import BACKENDS as VISION
from services.vision.core import VisionCore
from services.voice.backends import BACKENDS as VOICE
from services.voice.backends.simulated import SimulatedSpeaker, SimulatedSpeakerOptions
from services.voice.core import VoiceCore

CATALOGUE = load_catalogue()
REGISTRIES = {"audio": AUDIO, "range": RANGE, "vision": VISION, "motion": MOTION, "voice": VOICE}
PROTOCOLS = {"audio": TalkSensor, "range": DistanceSensor, "vision": EmotionSensor, "motion": Arms, "voice": Speaker}
HARDWARE = {
    "audio": "services.audio.backends.hardware:PyAudioTalkSensor",
    "range": "services.range.backends.hardware:HCSR04Sensor",
    "vision": "services.vision.backends.hardware:CameraEmotionSensor",
    "motion": "services.motion.backends.hardware:ServoArms",
    "voice": "services.voice.backends.hardware:PyAudioSpeaker",
}


def response(step: int, talk=9.0, cm=35.0, emotion=Emotion.SURPRISE) -> ParticipantResponse:
    return ParticipantResponse(
        robot="r1", step=step, action="joke_owl", talk_seconds=talk, distance_cm=cm, emotion=emotion, engagement=0.7
    )


@pytest.mark.parametrize("service", sorted(REGISTRIES))
def test_registries_offer_simulated_and_the_hardware_slot(service, monkeypatch) -> None:
    monkeypatch.delenv(f"MANAMI_{service.upper()}_BACKEND", raising=False)
    assert REGISTRIES[service]["hardware"] == HARDWARE[service]
    backend = make_backend(service, load_config(environ={}), REGISTRIES[service], participant=ParticipantFeed())
    assert isinstance(backend, PROTOCOLS[service])
    assert type(backend).__module__ == f"services.{service}.backends.simulated"


@pytest.mark.parametrize(("core_class", "value"), [(AudioCore, 9.0), (RangeCore, 35.0), (VisionCore, Emotion.SURPRISE)])
def test_sensor_cores_report_the_participants_response_of_that_step(core_class, value) -> None:
    feed = ParticipantFeed()
    backend = make_backend(
        core_class.service, load_config(environ={}), REGISTRIES[core_class.service], participant=feed
    )
    core = core_class("r1", backend)
    feed.put(response(1, talk=3.0, cm=80.0, emotion=Emotion.SAD))
    feed.put(response(2))
    reading = core.handle(SenseRequest(robot="r1", step=2, sensor=core.sensor, timeout=1.0))
    assert (reading.robot, reading.step) == ("r1", 2)
    assert reading_value(reading) == value


@pytest.mark.parametrize("core_class", [AudioCore, RangeCore, VisionCore])
def test_a_response_that_never_comes_is_no_reading_after_the_timeout(core_class) -> None:
    core = core_class(
        "r1",
        make_backend(
            core_class.service, load_config(environ={}), REGISTRIES[core_class.service], participant=ParticipantFeed()
        ),
    )
    started = time.monotonic()
    reading = core.handle(SenseRequest(robot="r1", step=5, sensor=core.sensor, timeout=0.05))
    assert 0.05 <= time.monotonic() - started < 1.0
    assert reading_value(reading) is None


def test_a_response_arriving_while_waiting_is_taken() -> None:
    feed = ParticipantFeed()
    timer = threading.Timer(0.05, feed.put, args=(response(3, talk=12.0),))
    timer.start()
    reading = AudioCore("r1", make_backend("audio", load_config(environ={}), AUDIO, participant=feed)).handle(
        SenseRequest(robot="r1", step=3, sensor="talk", timeout=5.0)
    )
    timer.join()
    assert reading.seconds == 12.0


class _Broken:
    def __init__(self, value):
        self.value = value

    def talk_seconds(self, step, timeout):
        if isinstance(self.value, Exception):
            raise self.value
        return self.value

    distance_cm = emotion = talk_seconds


@pytest.mark.parametrize(
    ("core_class", "value"),
    [
        (AudioCore, -2.0),
        (AudioCore, float("nan")),
        (RangeCore, float("inf")),
        (RangeCore, OSError("no echo")),
        (VisionCore, "bored"),
        (VisionCore, 3),
    ],
)
def test_a_back_end_value_out_of_range_or_a_failure_is_no_reading(core_class, value) -> None:
    reading = core_class("r1", _Broken(value)).handle(
        SenseRequest(robot="r1", step=1, sensor=core_class.sensor, timeout=1.0)
    )
    assert reading_value(reading) is None


def command(action_id: str, step: int = 1) -> ActionCommand:
    action = CATALOGUE.action(action_id)
    return ActionCommand(robot="r1", step=step, category=CATALOGUE.categories.index(action.category), action=action)


def test_motion_performs_then_rests_and_voice_says_the_words() -> None:
    dance = next(a for a in CATALOGUE.actions if a.motion is not Motion.REST)
    arms = make_backend("motion", load_config(environ={}), MOTION)
    done = MotionCore("r1", arms).handle(command(dance.id, step=4))
    assert (done.step, done.service, done.ok) == (4, "motion", True)
    assert list(arms.performed) == [dance.motion] and arms.position is Motion.REST
    speaker = make_backend("voice", load_config(environ={}), VOICE)
    assert VoiceCore("r1", speaker).handle(command(dance.id)).ok and list(speaker.said) == [dance.id]


def test_the_simulated_actuators_remember_only_their_last_actions() -> None:
    """A long demo or a fleet flat out must not grow: the last ``REMEMBERED`` are kept."""
    arms, speaker = SimulatedArms(SimulatedArmsOptions()), SimulatedSpeaker(SimulatedSpeakerOptions())
    dance, other = CATALOGUE.actions[0], CATALOGUE.actions[1]
    for i in range(REMEMBERED + 2):
        action = other if i >= 2 else dance
        arms.perform(action.motion)
        speaker.say(action)
    assert len(arms.performed) == len(speaker.said) == REMEMBERED
    assert set(speaker.said) == {other.id} and set(arms.performed) == {other.motion}


def test_an_actuator_failure_is_reported_not_raised() -> None:
    class Jammed:
        def say(self, action):
            raise OSError("device busy")

    done = VoiceCore("r1", Jammed()).handle(command(CATALOGUE.actions[0].id))
    assert not done.ok and done.error == "device busy"


def test_back_end_options_come_from_the_config_and_unknown_ones_are_named(tmp_path) -> None:
    file = tmp_path / "c.toml"
    file.write_text("[voice.options]\nseconds_per_word = 0.25\n[motion.options]\nspeed = 2\n")
    config = load_config(file, environ={})
    assert make_backend("voice", config, VOICE).seconds_per_word == 0.25
    with pytest.raises(BackendError, match="motion.options: SimulatedArms has no option 'speed'"):
        make_backend("motion", config, MOTION)
    with pytest.raises(BackendError, match="unknown back-end 'laser'"):
        make_backend("range", load_config(overrides={"range.backend": "laser"}, environ={}), RANGE)


def test_the_participant_answers_each_step_once_like_the_offline_person() -> None:
    from services.participant.person import SimulatedPerson

    core = ParticipantCore("r1", CATALOGUE, seed=11, params=PersonParams())
    twin = SimulatedPerson(CATALOGUE, seed=11)
    first = core.respond(command("joke_owl", step=1))
    expected = twin.respond("joke_owl")
    assert (first.step, first.talk_seconds, first.distance_cm, first.emotion) == (
        1,
        expected.talk_seconds,
        expected.distance_cm,
        expected.emotion,
    )
    assert core.respond(command("joke_owl", step=1)) is None  # the same step again


def test_time_a_request_queued_is_taken_off_its_timeout() -> None:
    core = RangeCore("r1", make_backend("range", load_config(environ={}), RANGE, participant=ParticipantFeed()))
    started = time.monotonic()
    reading = core.handle(SenseRequest(robot="r1", step=1, sensor="distance", timeout=5.0), waited=4.9)
    assert reading.cm is None and time.monotonic() - started < 1.0


def test_a_feed_that_missed_the_push_asks_for_the_response() -> None:
    asked: list[tuple[int, float]] = []

    def fetch(step: int, timeout: float) -> ParticipantResponse | None:
        asked.append((step, timeout))
        return response(step, cm=61.0) if len(asked) >= 3 else None  # the participant's session knows us now

    feed = ParticipantFeed(fetch=fetch)
    started = time.monotonic()
    assert feed.wait(7, timeout=5.0).distance_cm == 61.0
    assert [step for step, _ in asked] == [7, 7, 7] and all(t <= 0.2 for _, t in asked)
    assert time.monotonic() - started < 2.0
    assert feed.wait(7, timeout=0.0).distance_cm == 61.0  # kept


def test_the_participant_tells_its_stance_for_a_presence_probe_and_draws_nothing_for_it() -> None:
    """A probe (step 0: is anyone there?) gets how the person stands: before any action at their far
    distance with a neutral face, after one as in their last response, with no talk; their answers
    to the actions are the same as a person never probed (no draw of the random generator)."""
    core = ParticipantCore("r1", CATALOGUE, seed=11, params=PersonParams())
    unprobed = ParticipantCore("r1", CATALOGUE, seed=11, params=PersonParams())
    before = core.stance()
    assert (before.step, before.distance_cm, before.emotion, before.talk_seconds) == (0, 120.0, "neutral", 0.0)
    first = core.respond(command("joke_owl", step=1))
    after = core.stance()
    assert (after.step, after.distance_cm, after.emotion, after.talk_seconds) == (
        0,
        first.distance_cm,
        first.emotion,
        0.0,
    )
    assert unprobed.respond(command("joke_owl", step=1)) == first
    core.stance()
    assert core.respond(command("joke_owl", step=2)) == unprobed.respond(command("joke_owl", step=2))


@pytest.mark.parametrize(("core_class", "value"), [(RangeCore, 120.0), (VisionCore, Emotion.NEUTRAL)])
def test_a_probe_is_asked_of_the_participant_each_time_and_never_kept(core_class, value) -> None:
    """The simulated sensors answer a probe from the participant's query (its stance), never from a
    stance kept before: a participant that is gone shows nobody."""
    stances = [response(0, talk=0.0, cm=120.0, emotion=Emotion.NEUTRAL), None]
    feed = ParticipantFeed(fetch=lambda step, timeout: stances.pop(0) if step == 0 else None)
    core = core_class(
        "r1",
        make_backend(core_class.service, load_config(environ={}), REGISTRIES[core_class.service], participant=feed),
    )
    probe = SenseRequest(robot="r1", step=0, sensor=core.sensor, timeout=0.3)
    assert reading_value(core.handle(probe)) == value
    assert not feed.has(0)
    assert reading_value(core.handle(probe)) is None  # the participant gone: no answer, nobody there
