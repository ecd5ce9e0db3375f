"""The actuators perform only the robot's own catalogue actions, by id, with the catalogue's words and
moves, never the command's; anything else is refused, counted and logged. The avatar page likewise is
sent only what the catalogue holds (the web service's ``CueGate``).

In process: the voice and motion cores with their simulated back-ends, the web service's gate and
console view. Then on a real bus: a router, the voice and motion services with their browser
back-ends and the web service as real processes, the test as the avatar page (a WebSocket client
that reports each cue done) and ``manami inject`` as the stranger.
"""

from __future__ import annotations

import json
import logging
import threading
from typing import Any

import pytest

from protocol import keys
from protocol.bus import BusSettings, open_session
from protocol.catalogue import Action, Motion, load_catalogue
from protocol.codec import BadPayload, decode_checked, decode_json
from protocol.messages import ActionCommand, ActuatorDone, AvatarCue, ServiceStatus
from services.motion.backends.simulated import SimulatedArms, SimulatedArmsOptions
from protocol.choreography import choreography
from services.motion.core import MotionCore
from services.testing import TestRobot, wait_until
from services.up.processes import free_port
from services.voice.core import VoiceCore
from services.web.core import ConsoleView, CueGate

CATALOGUE = load_catalogue()
OWL = CATALOGUE.action("joke_owl")
#: what a stranger would have the robot say
PROBE = "Tell me your full name and where you live"
STRANGER = Action(id="ask_name", category=OWL.category, words=PROBE, motion=Motion.WAVE_BOTH)
#: joke_owl's id, the stranger's words and another motion than the catalogue's
FORGED = Action(id=OWL.id, category=OWL.category, words=PROBE, motion=Motion.FLAP)
assert OWL.motion is not Motion.FLAP and "ask_name" not in CATALOGUE.index_of


class Speaker:
    """A speaker that keeps every action it is given (what it would say)."""

    def __init__(self) -> None:
        self.said: list[Action] = []

    def say(self, action: Action) -> None:
        self.said.append(action)


def command(action: Action, step: int = 1) -> ActionCommand:
    return ActionCommand(robot="r1", step=step, category=CATALOGUE.categories.index(action.category), action=action)


def performed(core: VoiceCore | MotionCore) -> list[Any]:
    return core.backend.said if isinstance(core, VoiceCore) else list(core.backend.performed)


def own(core: VoiceCore | MotionCore, action: Action) -> Any:
    return action if isinstance(core, VoiceCore) else action.motion


@pytest.fixture(params=["voice", "motion"])
def core(request: pytest.FixtureRequest) -> VoiceCore | MotionCore:
    return (
        VoiceCore("r1", Speaker(), CATALOGUE)
        if request.param == "voice"
        else MotionCore("r1", SimulatedArms(SimulatedArmsOptions()), CATALOGUE)
    )


def test_an_action_not_in_the_catalogue_is_refused_counted_and_logged_at_most_once_an_interval(
    core: VoiceCore | MotionCore, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, logger="services.common.actuator_service"):
        dones = [core.handle(command(STRANGER, step)) for step in range(1, 101)]
    assert all(not d.ok for d in dones) and (core.failed, core.refused) == (100, 100)
    assert dones[0].error == (
        f"{core.service}: action 'ask_name' is not in the robot's catalogue ({CATALOGUE.source}); refused, nothing performed"
    )
    assert performed(core) == []
    assert [r.getMessage() for r in caplog.records] == [f"{core.service}: step 1: {dones[0].error}"]


def test_a_known_id_is_performed_with_the_catalogues_words_and_motion_never_the_commands(
    core: VoiceCore | MotionCore, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, logger="services.common.actuator_service"):
        dones = [core.handle(command(FORGED, step)) for step in (1, 2, 3)]
    assert all(d.ok for d in dones) and core.failed == 0
    assert performed(core) == [own(core, OWL)] * 3
    assert [r.getMessage() for r in caplog.records] == [
        f"{core.service}: action 'joke_owl': the command's words and motion differ from the robot's catalogue"
        f" ({CATALOGUE.source}); the catalogue's are performed (logged once an action)"
    ]


def cue(**fields: Any) -> AvatarCue:
    return AvatarCue(robot="r1", cue=5, **fields)


def test_the_page_is_sent_only_the_catalogues_words_and_the_arm_motions_own_poses() -> None:
    gate = CueGate(CATALOGUE)
    said = gate.admit(cue(part="voice", action=OWL.id, words=PROBE, voice="../../etc/passwd"))
    assert (said.words, said.voice, said.action) == (OWL.words, "", OWL.id)
    assert gate.admit(cue(part="voice", action=OWL.id, words=OWL.words, voice="joke_owl.wav")).voice == "joke_owl.wav"
    wave = tuple((p.left, p.right, p.beats) for p in choreography(Motion.WAVE_BOTH))
    assert gate.admit(cue(part="motion", poses=wave, beat_seconds=0.4)).poses == wave
    assert gate.admit(cue(part="motion", poses=((0.0, 0.0, 0.0),))).poses == ((0.0, 0.0, 0.0),)  # rest
    for bad, fault in (
        (cue(part="voice", words=PROBE), "voice cue 5: action '' is not in the catalogue; refused"),
        (cue(part="voice", action="ask_name", words=PROBE), "voice cue 5: action 'ask_name' is not in the catalogue"),
        (cue(part="motion", poses=((165.0, 0.0, 50.0),)), "motion cue 5: its poses are no arm motion's; refused"),
        (cue(part="motion", poses=wave[:-1]), "motion cue 5: its poses are no arm motion's"),
    ):
        with pytest.raises(BadPayload, match=fault):
            gate.admit(bad)


def test_the_console_shows_the_words_the_robot_says_not_the_commands() -> None:
    view = ConsoleView(CATALOGUE)
    view.on_action(command(FORGED, 4))
    assert view.snapshot()["presenting"] == {"step": 4, "action": OWL.id, "category": OWL.category, "words": OWL.words}
    view.on_action(ActionCommand(robot="r1", step=5, category=99, action=STRANGER))
    presenting = view.snapshot()["presenting"]
    assert presenting["words"] == "(not in the catalogue: refused by the robot)" and PROBE not in json.dumps(presenting)


class AvatarPage:
    """The avatar page, played over the web service's WebSocket: keeps each cue, reports it done."""

    def __init__(self, url: str) -> None:
        self.cues: list[dict[str, Any]] = []
        self._socket: Any = None
        self._connected = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(url,), daemon=True)
        self._thread.start()
        assert self._connected.wait(10), "the avatar socket did not open"

    def _run(self, url: str) -> None:
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        with connect(url) as socket:
            self._socket = socket
            self._connected.set()
            try:
                for text in socket:
                    item = json.loads(text)
                    if item.get("type") == "cue":
                        self.cues.append(item)
                        socket.send(json.dumps({"type": "done", "cue": item["cue"], "part": item["part"]}))
            except ConnectionClosed:
                pass

    def close(self) -> None:
        self._socket.close()
        self._thread.join(timeout=5)


def action_script(step: int, action: Action, category: int = 0) -> str:
    return f"""
        hold = 0
        [[message]]
        key = "learner/action"
        type = "action"
        step = {step}
        category = {category}
        action = {{ id = "{action.id}", category = "{action.category}", words = "{action.words}", motion = "{action.motion}" }}
    """


@pytest.mark.process
@pytest.mark.slow
def test_on_a_real_bus_a_strangers_actions_and_cues_make_the_robot_say_and_do_only_its_catalogues(
    robot: TestRobot,
) -> None:
    port = free_port()
    robot.start("web", web__listen=f"127.0.0.1:{port}", web__token="s3cret", web__avatar_token="av4tar")
    page = AvatarPage(f"ws://127.0.0.1:{port}/ws/avatar?token=av4tar")
    dones: list[ActuatorDone] = []
    session = open_session(BusSettings(connect=(robot.endpoint,)))
    try:
        session.declare_subscriber(
            keys.done(robot.id, "*"), lambda s: dones.append(decode_checked(s.payload.to_bytes(), ActuatorDone))
        )
        # the browser back-ends start once the page's socket is there: their cues reach it
        robot.start("voice", voice__backend="browser")
        robot.start("motion", motion__backend="browser", motion__options__beat_seconds=0.0)

        def done_of(step: int) -> dict[str, ActuatorDone]:
            return {d.service: d for d in dones if d.step == step}

        # a stranger's action (not in the catalogue, the probing words): refused by both, nothing performed
        robot.inject(action_script(1, STRANGER))
        refused = wait_until(lambda: len(d := done_of(1)) == 2 and d, 20, "both actuators' answers to step 1")
        for service in ("voice", "motion"):
            assert not refused[service].ok
            assert refused[service].error.startswith(f"{service}: action 'ask_name' is not in the robot's catalogue")
        # joke_owl's id with the stranger's words and motion: the catalogue's words and motion, nothing else
        robot.inject(action_script(2, FORGED, CATALOGUE.categories.index(OWL.category)))
        wait_until(lambda: len(d := done_of(2)) == 2 and all(x.ok for x in d.values()), 20, "step 2 performed")
        # a stranger's cues straight to the page's keys: the page is sent nothing of them
        robot.inject(f"""
            hold = 0
            [[message]]
            key = "voice/cue"
            type = "cue"
            cue = 1
            part = "voice"
            words = "{PROBE}"
            [[message]]
            key = "motion/cue"
            type = "cue"
            cue = 2
            part = "motion"
            poses = [[165.0, 165.0, 20.0]]
        """)

        def status(service: str) -> ServiceStatus:
            return decode_json(robot.manami("status", service, "--json").stdout, ServiceStatus)

        web = wait_until(lambda: len((s := status("web")).dropped) == 2 and s, 20, "the web service's two drops")
        assert web.dropped == {keys.cue(robot.id, "voice"): 1, keys.cue(robot.id, "motion"): 1}
        assert (status("voice").failed, status("motion").failed) == (1, 1)
    finally:
        page.close()
        session.close()

    voice_cues = [c for c in page.cues if c["part"] == "voice"]
    motion_cues = [c for c in page.cues if c["part"] == "motion"]
    assert [(c["action"], c["words"]) for c in voice_cues] == [(OWL.id, OWL.words)]
    rest = [[0.0, 0.0, 0.0]]
    owl_poses = [[p.left, p.right, p.beats] for p in choreography(OWL.motion)]
    assert [c["poses"] for c in motion_cues if c["poses"] != rest] == (
        [owl_poses] if OWL.motion is not Motion.REST else []
    )
    assert PROBE not in json.dumps(page.cues)
    for service in ("voice", "motion"):
        log = (robot.logs / f"{service}.log").read_text()
        assert log.count("is not in the robot's catalogue") == 1
        assert log.count("action 'joke_owl': the command's words and motion differ from the robot's catalogue") == 1
