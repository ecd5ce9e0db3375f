"""The web service's decisions without a server (PageGate, the console's controls, ConsoleView),
the browser back-ends' arithmetic, and the web service as a real process refusing bad input."""

from __future__ import annotations

import json
import struct

import msgspec
import pytest

from protocol.catalogue import load_catalogue
from protocol.codec import MAX_PAYLOAD, BadPayload, decode_json
from protocol.messages import AvatarDone, CameraFrame, Marker, MicLevel, ServiceStatus, StepRecord
from services.audio.backends.browser import SAMPLES_PER_LEVEL, BrowserTalkSensor, level_samples
from services.audio.talk import EnergyDetector, TalkMeter, frame_levels
from services.learner.algorithms import make_learner
from services.learner.params import LearnerParams
from services.learner.replay import replay
from services.learner.step import settle_step
from services.range.backends.browser import pinhole_distance_cm
from services.testing import TestRobot, step_record, wait_until
from services.up.processes import free_port
from services.web.core import ConsoleView, PageGate, control_from_console, token_ok

JPEG = b"\xff\xd8\xff\xe0" + bytes(1000)


def frame(taken_ms: float = 1.7e12, jpeg: bytes = JPEG) -> bytes:
    return struct.pack("<d", taken_ms) + jpeg


def test_the_gate_turns_the_pages_media_and_done_reports_into_bus_messages() -> None:
    gate = PageGate("r1")
    camera = gate.admit(frame())
    assert camera == CameraFrame(robot="r1", jpeg=JPEG, seq=1, taken=1.7e9)
    assert gate.admit('{"type": "level", "rms": 0.25, "seconds": 0.1, "taken": 2000}') == MicLevel(
        robot="r1", rms=0.25, seconds=0.1, taken=2.0
    )
    assert gate.admit('{"type": "done", "cue": 7, "part": "voice"}') == AvatarDone(robot="r1", cue=7, part="voice")


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (frame(jpeg=b"\xff\xd8" + bytes(MAX_PAYLOAD)), "over the 65536-byte limit"),
        (frame(jpeg=b"\xff\xd8" + bytes(62 * 1024)), "a JPEG of 63490 bytes is over the 61440-byte limit"),
        (frame(jpeg=b"GIF89a" + bytes(10)), "a clock stamp and a JPEG"),
        (frame(taken_ms=float("nan")), "is not a time"),
        ("{not json", "not a level or a done report"),
        ('{"type": "teleport"}', "not a level or a done report"),
        ('{"type": "level", "rms": 3.0}', "Expected `float` <= 1"),
        ('{"type": "level", "rms": 0.1, "robot": "other"}', "unknown field `robot`"),  # a page names no robot
        ('{"type": "done", "cue": -1, "part": "voice"}', "Expected `int` >= 0"),
        ('{"type": "done", "cue": 1, "part": "learner"}', "Invalid enum value 'learner'"),
    ],
)
def test_the_gate_refuses_what_a_page_may_not_send_and_says_why(data, reason) -> None:
    with pytest.raises(BadPayload, match=reason.replace("(", r"\(").replace("`", "`")):
        PageGate("r1").admit(data)


def test_console_buttons_become_control_commands_and_the_token_is_checked() -> None:
    command = control_from_console('{"command": "marker", "note": "laughs"}', "r1", step=4)
    assert (command.command, command.note, command.step, command.source) == ("marker", "laughs", 4, "console")
    assert command.time > 0
    for bad in ('{"command": "explode"}', '{"command": "marker", "note": "%s"}' % ("x" * 1001), "[]"):
        with pytest.raises(BadPayload, match="not a control"):
            control_from_console(bad, "r1", step=0)
    assert (
        token_ok("abc", "abc") and not token_ok("abd", "abc") and not token_ok(None, "abc") and not token_ok("", "abc")
    )


def test_the_console_view_mirrors_the_learners_q_table_and_r_values_from_the_records() -> None:
    catalogue = load_catalogue()
    learner = make_learner("frac", catalogue=catalogue, seed=5)
    records: list[StepRecord] = []
    for talk in (12.0, 0.0, 6.0, 0.0, 9.0, 3.0):
        records.append(settle_step(learner, learner.choose(), talk, 30.0, None, robot="r1"))
    view = ConsoleView(catalogue, "frac", LearnerParams())
    for record in records:
        view.on_record(record)
    shown = view.snapshot()
    assert shown["q"] == [[round(v, 3) for v in row] for row in learner.q.tolist()]
    assert shown["r"] == [round(learner.r_value(c), 3) for c in range(len(catalogue.categories))]
    assert [h["talk"] for h in shown["history"]] == [12.0, 0.0, 6.0, 0.0, 9.0, 3.0]
    assert shown["step"]["step"] == 6 and shown["step"]["category"] == catalogue.categories[records[-1].category]
    json.dumps(shown)  # what the console is sent
    assert replay(records, make_learner("frac", catalogue=catalogue, seed=5)).q.tolist() == learner.q.tolist()


def test_the_console_flags_a_marker_that_looks_like_personal_data() -> None:
    view = ConsoleView(load_catalogue(), "frac", LearnerParams())
    notes = ("she laughed at the owl", "child's name: Aiko T., age 4")
    view.on_record(step_record(step=1, markers=tuple(Marker(time=1.0, note=note, source="console") for note in notes)))
    shown = view.snapshot()["markers"]
    assert [(m["note"], m["step"]) for m in shown] == [(note, 1) for note in notes]
    assert shown[0]["warning"] == ""
    assert shown[1]["warning"] == (
        'marker "child\'s name: Aiko T., age 4" looks like it holds personal data (a name, an age); it is kept '
        "in the step log as typed: note what happened, not who the child is"
    )


def test_a_level_is_a_frame_of_its_rms_for_the_microphones_talk_rule() -> None:
    sensor = BrowserTalkSensor()  # not entered: no session
    assert "talk by the energy rule" in sensor.describe()  # what the audio service's log says it runs
    rule = sensor.rule
    # 100 samples a second: a window is 30 levels, and 3 of them (0.3 s) make it talk
    assert (rule.frame_length, rule.window_length, rule.min_voiced_samples) == (SAMPLES_PER_LEVEL, 300, 30)
    assert frame_levels(level_samples(0.5), SAMPLES_PER_LEVEL)[0] == pytest.approx(16384, abs=1)
    # 7.0 s of talk at level 0.2 then silence, ten levels a second: windows 1-3 talk (the third has
    # 1.0 s of it), the fourth none: 9 s, as the paper's 3 s windows count it
    meter = TalkMeter(EnergyDetector(1000, rule.frame_length), rule)
    levels = [0.2] * 70 + [0.0] * 60
    assert any(meter.feed(level_samples(level)) for level in levels)
    assert meter.talk_seconds == 9.0


@pytest.mark.parametrize(
    ("face", "frame_width", "fov", "expected"),
    [
        (49, 320, 60.0, 82.0),  # the astronaut in the page's 320 px frame: 277.1 px focal length
        (98, 640, 60.0, 82.0),  # the same face at twice the resolution
        (100, 640, 90.0, 46.4),  # a wide-angle camera: focal length 320 px
    ],
)
def test_the_pinhole_estimate_by_hand(face, frame_width, fov, expected) -> None:
    assert pinhole_distance_cm(face, frame_width, 14.5, fov) == pytest.approx(expected, abs=0.05)


@pytest.mark.slow
@pytest.mark.process
def test_the_web_service_drops_and_counts_oversized_and_malformed_socket_messages(robot: TestRobot) -> None:
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    port = free_port()
    robot.start("web", web__listen=f"127.0.0.1:{port}", web__token="s3cret")
    with connect(f"ws://127.0.0.1:{port}/ws/avatar", max_size=None) as socket:
        socket.send(frame(jpeg=b"\xff\xd8" + bytes(100_000)))  # over the bus's limit
        socket.send("{not json")
        socket.send('{"type": "level", "rms": -1}')
        socket.send('{"type": "level", "rms": 0.5}')  # the one good message
        socket.send(frame())
    with pytest.raises(InvalidStatus):
        connect(f"ws://127.0.0.1:{port}/ws/console?token=wrong").close()
    with connect(f"ws://127.0.0.1:{port}/ws/console?token=s3cret") as console:
        state = json.loads(console.recv(timeout=10))
        assert state["step"] is None and state["alive"]["avatar"] is False
        console.send(b"\x00binary")
        console.send('{"command": "dance"}')

    def status() -> ServiceStatus:
        return decode_json(robot.manami("status", "web", "--json").stdout, ServiceStatus)

    counted = wait_until(lambda: (s := status()).dropped.get("ws/console") == 2 and s, 20, "the drops to be counted")
    assert counted.dropped["ws/avatar"] == 3 and counted.received["ws/avatar"] == 2
    assert msgspec.to_builtins(counted)["service"] == "web"


@pytest.mark.slow
@pytest.mark.process
def test_browser_back_ends_drop_and_count_bad_messages_on_the_pages_keys(robot: TestRobot) -> None:
    robot.start("audio", audio__backend="browser")
    robot.start("range", range__backend="browser")
    robot.inject("""
        hold = 0
        [[message]]
        key = "web/level"
        raw_hex = "c1"
        [[message]]
        key = "web/level"
        type = "level"
        robot = "someone-else"
        rms = 0.5
        [[message]]
        key = "web/frame"
        raw = "not msgpack at all"
        [[message]]
        key = "web/level"
        type = "level"
        rms = 0.25
    """)

    def status(service: str) -> ServiceStatus:
        return decode_json(robot.manami("status", service, "--json").stdout, ServiceStatus)

    level_key, frame_key = f"manami/{robot.id}/web/level", f"manami/{robot.id}/web/frame"
    audio = wait_until(lambda: (s := status("audio")).received.get(level_key) and s, 20, "audio to hear the level")
    assert (audio.dropped[level_key], audio.received[level_key]) == (2, 1)
    assert status("range").dropped[frame_key] == 1
