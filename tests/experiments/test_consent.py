"""Consent the robot enforces (issue 22, part 3): the scopes and their checks, the commands that
set and show them, the session a consent gives (no vision without emotion, nobody without audio),
the step a sensor left out gives, and the gate of the tools that show or keep raw media. Pure:
no process, no bus."""

from __future__ import annotations

import argparse
import json

import msgspec
import pytest

from protocol.codec import encode_json
from protocol.messages import (
    ActuatorDone,
    CameraFrame,
    DistanceReading,
    Emotion,
    EmotionReading,
    SenseRequest,
    StepRecord,
    TalkReading,
)
from services.cli import main
from services.config import Config
from services.common.consent import (
    SCOPES,
    ConsentError,
    change_scopes,
    media_decision,
    parse_scopes,
    session_plan,
)
from services.experiments.runners import RobotRunner, SimulatedRunner
from services.experiments.study import (
    StudyError,
    add_participant,
    load_added,
    load_session,
    run_participant,
    set_consent,
)
from services.learner.algorithms import FracQLearning
from services.learner.cycle import Deadlines, InteractionCycle
from services.learner.replay import replay
from services.tools.common import add_media_argument, media_gate
from services.up.command import consent_overrides
from services.web.app import asset
from services.web.core import PageGate

ALIVE = {"audio", "range", "motion", "voice"}  # no vision: it is not started without emotion consent


# --- the scopes ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "scopes"),
    [
        ("camera,audio", ("camera", "audio")),
        (" Audio , camera,audio", ("camera", "audio")),  # once each, in SCOPES order, any case
        ("all", SCOPES),
        ("none", ()),
        ("recording", ("recording",)),
    ],
)
def test_scopes_are_parsed_in_order(text, scopes) -> None:
    assert parse_scopes(text) == scopes


@pytest.mark.parametrize(
    ("text", "error"),
    [
        ("face,audio", "consent 'face,audio': 'face' is not a scope; give some of camera, audio, emotion, recording"),
        ("", "consent '': no scope is not a scope"),
    ],
)
def test_a_bad_scope_is_one_line_naming_it(text, error) -> None:
    with pytest.raises(ConsentError, match="^" + error.replace("(", r"\(")):
        parse_scopes(text)


@pytest.mark.parametrize(
    ("current", "grant", "withdraw", "result"),
    [
        ((), SCOPES, ("recording",), ("camera", "audio", "emotion")),
        (("camera", "audio"), ("emotion",), (), ("camera", "audio", "emotion")),
        (SCOPES, (), ("emotion", "recording"), ("camera", "audio")),
        (("audio",), (), ("camera",), ("audio",)),  # withdrawing what was not given changes nothing
    ],
)
def test_scopes_are_given_and_withdrawn(current, grant, withdraw, result) -> None:
    assert change_scopes(current, grant, withdraw) == result


@pytest.mark.parametrize(
    ("current", "grant", "withdraw", "error"),
    [
        ((), ("audio", "emotion"), (), "emotion inference needs the camera"),
        (SCOPES, (), ("camera",), "emotion inference needs the camera"),  # withdrawing camera: emotion too, said
    ],
)
def test_contradicting_scopes_are_refused(current, grant, withdraw, error) -> None:
    with pytest.raises(ConsentError, match=error):
        change_scopes(current, grant, withdraw)


# --- the session a consent gives -----------------------------------------------------------------
@pytest.mark.parametrize(
    ("scopes", "camera_gives_distance", "not_sensed", "left_out", "camera"),
    [
        (SCOPES, False, (), (), True),
        (("camera", "audio", "emotion"), True, (), (), True),  # recording is the tools' business
        (("camera", "audio"), False, ("emotion",), ("vision",), True),
        (("audio",), False, ("emotion",), ("vision",), False),  # the HC-SR04 needs no camera
        (("audio",), True, ("distance", "emotion"), ("range", "vision"), False),  # the page's camera gave distance
        (("camera", "audio"), True, ("emotion",), ("vision",), True),
    ],
)
def test_what_a_session_senses_follows_the_consent(scopes, camera_gives_distance, not_sensed, left_out, camera) -> None:
    plan = session_plan(scopes, camera_gives_distance=camera_gives_distance)
    assert (plan.not_sensed, plan.left_out, plan.camera, plan.microphone) == (not_sensed, left_out, camera, True)


@pytest.mark.parametrize("scopes", [(), ("camera", "emotion", "recording")])
def test_without_audio_nobody_is_run(scopes) -> None:
    with pytest.raises(ConsentError, match="^no consent to audio: the talk length is the main reward"):
        session_plan(scopes)


def test_manami_up_leaves_out_vision_and_tells_the_learner_and_the_page(capsys) -> None:
    services = ["router", "audio", "range", "vision", "motion", "voice", "web", "learner"]
    kept, overrides = consent_overrides(("audio",), services, Config(), True, {"learner.begin_with": ["avatar"]})
    assert kept == ["router", "audio", "motion", "voice", "web", "learner"]
    assert overrides == {
        "learner.not_sensed": ["distance", "emotion"],
        "learner.wait_for": ["audio", "motion", "voice"],
        "web.camera": False,
    }
    assert capsys.readouterr().out == (
        "manami up: consent audio: not sensed: distance, emotion (range, vision not started); camera off\n"
    )
    kept, overrides = consent_overrides(SCOPES, services, Config(), False, {})
    assert kept == services and overrides == {
        "learner.not_sensed": [],
        "learner.wait_for": list(Config().learner.wait_for),
    }


# --- the step a sensor left out gives ------------------------------------------------------------
def consented_step(not_sensed: tuple[str, ...]) -> tuple[InteractionCycle, list]:
    cycle = InteractionCycle(
        FracQLearning(seed=3),
        "r1",
        Deadlines(grace=0.5),
        ALIVE if not_sensed else ALIVE | {"vision"},
        clock=lambda: 7.0,
        expected=("audio", "range", "motion", "voice"),
        not_sensed=not_sensed,
    )
    cycle.begin(0.0)
    cycle.handle(ActuatorDone(robot="r1", step=1, service="motion"), 0.1)
    cycle.handle(ActuatorDone(robot="r1", step=1, service="voice"), 0.2)
    cycle.handle(TalkReading(robot="r1", step=1, seconds=7.0), 1.0)  # +1
    return cycle, cycle.handle(DistanceReading(robot="r1", step=1, cm=30.0), 1.1)  # +1


def test_a_step_without_emotion_consent_is_not_degraded_and_says_so() -> None:
    cycle, (record,) = consented_step(("emotion",))
    assert isinstance(record, StepRecord)  # no sense request to vision: the step settled on the distance
    # s = 1 + 1 + 0 = 2: state 2, reward +5; the emotion term is 0 and the step is not degraded
    assert (record.emotion, record.score, record.next_state, record.reward) == (None, 2.0, 2, 5.0)
    assert (record.degraded, record.degraded_sensors, record.not_sensed) == (False, (), ("emotion",))
    assert json.loads(encode_json(record))["not_sensed"] == ["emotion"]
    # a reading of it (`manami inject`) is nobody's answer: stale
    stale = cycle.stale
    assert cycle.handle(EmotionReading(robot="r1", step=2, emotion=Emotion.HAPPY), 2.0) == []
    assert cycle.stale == stale + 1
    # the log replays: a fresh learner with the same seed gives the same record, not_sensed and all
    replay([record], FracQLearning(seed=3))


def test_a_step_with_every_sensor_logs_no_not_sensed_field() -> None:
    cycle, (request,) = consented_step(())
    assert isinstance(request, SenseRequest) and request.sensor == "emotion"
    (record,) = cycle.handle(EmotionReading(robot="r1", step=1, emotion=Emotion.HAPPY), 1.2)
    assert record.not_sensed is msgspec.UNSET and b"not_sensed" not in encode_json(record)  # the log as before


def test_an_unknown_sensor_left_out_is_refused() -> None:
    with pytest.raises(ValueError, match=r"not_sensed: no sensor \['smell'\]"):
        InteractionCycle(FracQLearning(seed=3), "r1", Deadlines(), ALIVE, not_sensed=("smell",))


# --- the commands --------------------------------------------------------------------------------
def test_participants_add_records_no_consent_by_default_and_what_it_is_told(tmp_path, capsys) -> None:
    study = str(tmp_path / "study")
    assert main(["participants", "add", "--study", study, "--id", "S01"]) == 0
    assert (
        main(["participants", "add", "--study", study, "--id", "S02", "--consent", "all", "--no-consent", "recording"])
        == 0
    )
    out = capsys.readouterr().out.splitlines()
    assert out[1] == "S01: consent none (not run on the robot without audio; no media recorded)"
    assert out[3] == "S02: consent camera,audio,emotion (every sensor is on; no media recorded)"
    assert json.loads((tmp_path / "study" / "S02" / "participant.json").read_text())["consent"] == [
        "camera",
        "audio",
        "emotion",
    ]
    assert main(["participants", "consent", "S01", "--study", study, "--consent", "audio,recording"]) == 0
    assert main(["participants", "consent", "S02", "--study", study, "--no-consent", "emotion"]) == 0
    assert capsys.readouterr().out.splitlines() == [
        "S01: consent was none, is now audio,recording",
        "S01: consent audio,recording (not sensed: emotion (vision not started); camera off; "
        "media may be recorded with --include-media)",
        "S02: consent was camera,audio,emotion, is now camera,audio",
        "S02: consent camera,audio (not sensed: emotion (vision not started); camera on; no media recorded)",
    ]
    assert load_added(study, "S01").consent == ("audio", "recording")
    assert main(["experiment", "status", "--study", study]) == 0
    status = capsys.readouterr().out.splitlines()
    assert status[0].endswith("answers in consent")
    assert status[1].endswith("none       audio,recording") and status[2].endswith("none       camera,audio")


@pytest.mark.parametrize(
    ("argv", "error"),
    [
        (["participants", "add", "--consent", "faces"], "argument --consent: consent 'faces': 'faces' is not a scope"),
        (["participants", "add", "--consent", "audio,emotion"], "emotion inference needs the camera"),
        (["participants", "consent", "S09", "--consent", "audio"], "S09 was not added to"),
    ],
)
def test_bad_consent_flags_are_one_line(tmp_path, capsys, argv, error) -> None:
    try:
        code = main([*argv, "--study", str(tmp_path / "study")])
    except SystemExit as exc:  # argparse's: a flag's value it cannot take
        code = exc.code
    assert code == 2
    assert error in capsys.readouterr().err


@pytest.mark.parametrize(
    ("consent", "error"),
    [
        (None, r"^S03: no consent on record \(.*participant\.json\); add them with `manami participants add"),
        (("camera", "emotion", "recording"), "^S03: no consent to audio: the talk length is the main reward"),
    ],
)
def test_the_robot_runs_nobody_without_consent_to_audio(tmp_path, consent, error) -> None:
    if consent is not None:
        add_participant(tmp_path, "S03", consent=consent)
    with pytest.raises(StudyError, match=error):
        run_participant(tmp_path, "S03", NoRobot(), say=lambda s: None)
    assert load_session(tmp_path, "S03") is None  # refused before anything was written


class NoRobot(RobotRunner):
    """The robot runner up to starting `manami up`: what it would run, then a failure."""

    def run(self, algorithm, folder, duration_seconds, seed, say):
        self.ran = self.argv(algorithm, folder, duration_seconds, seed)
        raise RuntimeError("no robot here")


class OfflineRobot(RobotRunner):
    """The robot runner whose `manami up` is the offline session: its argv kept, a part in no time."""

    def run(self, algorithm, folder, duration_seconds, seed, say):
        self.ran.append(self.argv(algorithm, folder, duration_seconds, seed))
        return SimulatedRunner(2).run(algorithm, folder, duration_seconds, seed, say)


def test_consent_withdrawn_in_the_pause_holds_for_the_second_part(tmp_path) -> None:
    add_participant(tmp_path, "S01", consent=SCOPES)
    runner = OfflineRobot()
    runner.ran = []

    def withdraw(seconds, say):  # the parents change their mind between the parts
        set_consent(tmp_path, "S01", withdraw=("emotion",))

    said: list[str] = []
    record = run_participant(tmp_path, "S01", runner, pause_seconds=1, say=said.append, pause=withdraw)
    assert record.complete and [argv[-1] for argv in runner.ran] == [
        "camera,audio,emotion,recording",
        "camera,audio,recording",
    ]
    assert "S01: consent now camera,audio,recording: not sensed: emotion (vision not started); camera on" in said
    # audio withdrawn in the pause: the second part is not run, and stays to do
    add_participant(tmp_path, "S03", consent=SCOPES)
    runner.ran = []
    with pytest.raises(StudyError, match="^S03: no consent to audio"):
        run_participant(
            tmp_path,
            "S03",
            runner,
            pause_seconds=1,
            say=said.append,
            pause=lambda seconds, say: set_consent(tmp_path, "S03", withdraw=("audio",)),
        )
    assert [p.status for p in load_session(tmp_path, "S03").parts] == ["done", "pending"] and len(runner.ran) == 1


def test_the_robot_runs_a_participant_with_their_consent_and_a_simulation_needs_none(tmp_path) -> None:
    add_participant(tmp_path, "S05", consent=("camera", "audio"))
    runner = NoRobot()
    said: list[str] = []
    with pytest.raises(RuntimeError, match="no robot here"):
        run_participant(tmp_path, "S05", runner, pause_seconds=0, say=said.append)
    assert "S05: consent camera,audio: not sensed: emotion (vision not started); camera on" in said
    assert runner.ran[-2:] == ["--consent", "camera,audio"]
    # a simulated person is nobody: no consent on record is needed
    assert run_participant(tmp_path, "S07", SimulatedRunner(2), pause_seconds=0, say=lambda s: None).complete
    # S07 on the robot later: their consent is recorded in a participant.json of their own
    assert main(["participants", "consent", "S07", "--study", str(tmp_path), "--consent", "audio"]) == 0
    entry = load_added(tmp_path, "S07")
    assert (entry.order, entry.consent, entry.pseudonym) == ("AB", ("audio",), False)


# --- the tools' gate -----------------------------------------------------------------------------
def tool_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_media_argument(parser)
    return parser.parse_args(argv)


FRAME = CameraFrame(robot="r1", jpeg=b"\xff\xd8frame")


@pytest.mark.parametrize(
    ("argv", "passes"),
    [((), False), (("--include-media", "--participant", "S01"), True)],
    ids=["not asked", "asked, consented"],
)
def test_media_pass_a_tool_when_both_the_command_asks_and_the_participant_consented(tmp_path, argv, passes) -> None:
    add_participant(tmp_path, "S01", consent=("audio", "recording"))
    gate = media_gate(tool_args(*argv, "--study", str(tmp_path)))
    assert gate.passes(FRAME) is passes
    if passes:
        assert gate.announcement("manami record") == (
            "manami record: --include-media: raw media (CameraFrame, MicAudio) is passed on too (S01 consented to its recording)"
        )


@pytest.mark.parametrize(
    ("argv", "error"),
    [
        (("--include-media",), "--include-media needs --participant P (and --study DIR)"),
        (("--include-media", "--participant", "S02"), "S02 did not consent to the recording of media (consent: audio)"),
        (("--include-media", "--participant", "S09"), "--participant S09: not in the study"),
        (("--participant", "S01"), "--participant names whose media --include-media passes on"),
    ],
)
def test_a_tool_asked_for_media_it_may_not_pass_refuses_to_start(tmp_path, argv, error) -> None:
    add_participant(tmp_path, "S01", consent=("audio", "recording"))
    add_participant(tmp_path, "S02", consent=("audio",))
    with pytest.raises(ValueError, match=error.replace("(", r"\(").replace(")", r"\)")):
        media_gate(tool_args(*argv, "--study", str(tmp_path)))


def test_media_decision_needs_both() -> None:
    assert media_decision(True, ("recording",), "S01") is None
    assert media_decision(False, ("recording",), "S01") == "raw media is left out unless --include-media is given"


# --- the browser page ----------------------------------------------------------------------------
def test_the_page_sends_no_frame_without_camera_consent_and_shows_what_is_in_use() -> None:
    with pytest.raises(Exception, match="the camera is off"):
        PageGate("r1", camera=False).admit(b"\x00" * 8 + b"\xff\xd8jpeg")
    assert isinstance(PageGate("r1").admit(b"\x00" * 8 + b"\xff\xd8jpeg"), CameraFrame)
    html, script = asset("avatar.html").decode(), asset("avatar.js").decode()
    for element in (
        'id="camera-in-use" data-on="false">camera off<',
        'id="mic-in-use" data-on="false">microphone off<',
    ):
        assert element in html
    # the indicators follow the stream's live tracks; the camera is asked for only with consent
    assert "shown.dataset.on = String(on);" in script and 't.readyState === "live"' in script
    assert "video: camera ? { width: 640, height: 480 } : false" in script


def test_the_console_shows_a_sensor_left_out_as_not_sensed() -> None:
    from protocol.catalogue import load_catalogue
    from services.web.core import ConsoleView

    _, (record,) = consented_step(("emotion",))
    view = ConsoleView(load_catalogue())
    view.on_record(record)
    assert view.snapshot()["step"]["not_sensed"] == ["emotion"]
    assert 'step.not_sensed.includes(sensor) ? "not sensed (no consent)"' in asset("console.js").decode()
