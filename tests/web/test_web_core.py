"""The web service's decisions without a server (PageGate, the console's controls, ConsoleView),
the browser back-ends' arithmetic, and the web service as a real process refusing bad input."""

from __future__ import annotations

import json
import struct
import time
import wave

import msgspec
import numpy as np
import pytest

from protocol.catalogue import load_catalogue
from protocol.codec import MAX_PAYLOAD, BadPayload, decode_json
from protocol.messages import MIC_RATE, AvatarDone, CameraFrame, Marker, MicAudio, ServiceStatus, StepRecord
from services.audio import speech_sample
from services.audio.backends.browser import BrowserTalkSensor
from services.audio.talk import TalkRule, talk_from_labels
from services.audio.vad import SILERO_VAD, SileroDetector
from services.learner.algorithms import make_learner
from services.learner.params import LearnerParams
from services.learner.replay import replay
from services.learner.step import settle_step
from services.range.backends.browser import pinhole_distance_cm
from services.testing import TestRobot, step_record, wait_until
from services.up.processes import free_port
from services.web.core import AudioBudget, ConsoleView, PageGate, control_from_console, token_ok

from services.common.page_feed import SOUND_KEPT

JPEG = b"\xff\xd8\xff\xe0" + bytes(1000)


def frame(taken_ms: float = 1.7e12, jpeg: bytes = JPEG) -> bytes:
    return struct.pack("<d", taken_ms) + jpeg


def sound(start: int = 0, pcm: bytes = bytes(3200), taken_ms: float = 2000.0) -> bytes:
    """What the page sends of its microphone (avatar.js): its clock, ``PCM1``, the first sample's index, PCM."""
    return struct.pack("<d4sQ", taken_ms, b"PCM1", start) + pcm


def test_the_gate_turns_the_pages_media_and_done_reports_into_bus_messages() -> None:
    gate = PageGate("r1")
    camera = gate.admit(frame())
    assert camera == CameraFrame(robot="r1", jpeg=JPEG, seq=1, taken=1.7e9)
    pcm = struct.pack("<4h", 0, 1000, -1000, 32767)
    assert gate.admit(sound(start=1600, pcm=pcm)) == MicAudio(robot="r1", pcm=pcm, start=1600, taken=2.0)
    assert gate.admit('{"type": "done", "cue": 7, "part": "voice"}') == AvatarDone(robot="r1", cue=7, part="voice")


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (frame(jpeg=b"\xff\xd8" + bytes(MAX_PAYLOAD)), "over the 65536-byte limit"),
        (frame(jpeg=b"\xff\xd8" + bytes(62 * 1024)), "a JPEG of 63490 bytes is over the 61440-byte limit"),
        (frame(jpeg=b"GIF89a" + bytes(10)), "a clock stamp and a JPEG or sound"),
        (frame(taken_ms=float("nan")), "is not a time"),
        (sound(pcm=bytes(16002)), "sound of 16002 bytes: 16-bit samples, at most 16000 bytes a message"),
        (sound(pcm=bytes(33)), "sound of 33 bytes: 16-bit samples"),
        (sound(taken_ms=-1.0), "the sound's clock stamp -1.0 is not a time"),
        (sound()[:15], "cut short in its header"),
        ("{not json", "not a done report"),
        ('{"type": "teleport"}', "not a done report"),
        ('{"type": "level", "rms": 0.5}', "not a done report"),  # a page sends its sound, not levels
        ('{"type": "done", "cue": 1, "part": "voice", "robot": "other"}', "unknown field `robot`"),  # no robot named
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


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_the_pages_sound_is_bounded_to_its_rate_and_the_rest_dropped() -> None:
    clock = Clock()
    budget = AudioBudget(rate=17600, burst=16000, clock=clock)
    assert budget.take(16000) and not budget.take(1)  # a full second at once, then nothing more
    clock.now = 0.5  # half a second: 8800 samples back
    assert budget.take(8800) and not budget.take(1)
    clock.now = 60.0  # a minute idle: never more than the burst
    assert budget.take(16000) and not budget.take(1)
    # through the gate: ten 0.1 s chunks at once pass, the eleventh is refused, 0.1 s later one passes again
    clock.now = 0.0
    gate = PageGate("r1", budget=AudioBudget(clock=clock))
    assert all(gate.admit(sound(start=1600 * n)) for n in range(10))
    with pytest.raises(BadPayload, match=r"over the page's budget \(17600 samples a second, bursts of 16000\)"):
        gate.admit(sound(start=16000))
    clock.now = 1600 / 17600
    assert gate.admit(sound(start=17600)).start == 17600


def page_stream(sensor: BrowserTalkSensor, samples: np.ndarray, chunk: int = 1600) -> None:
    """``samples`` as the page sends them, one stream from index 0, into the sensor's feed (no bus)."""
    for start in range(0, len(samples), chunk):
        part = samples[start : start + chunk].astype("<i2").tobytes()
        sensor.feed._on_audio(MicAudio(robot="r1", pcm=part, start=start))


def square(rms: int, seconds: float) -> np.ndarray:
    return np.resize(np.array([rms, -rms], np.int16), int(seconds * MIC_RATE))


def test_the_energy_rule_on_the_pages_sound_is_calibrated_on_each_stream() -> None:
    sensor = BrowserTalkSensor(detector="energy")  # not entered: no session, the feed filled by hand
    assert "talk by the energy rule" in sensor.describe()
    # 2 s of ambient at RMS 100: threshold 4 x 100 = 400; then 7 s of talk at RMS 2000 and silence:
    # windows 1-3 talk (the third has 1.0 s of it), the fourth none: 9 s
    page_stream(sensor, np.concatenate([square(100, 2.0), square(2000, 7.0), square(0, 6.0)]))
    assert sensor.listen(1, time.monotonic() + 5, cursor=20) == 9.0
    assert sensor.threshold == 400
    # the page opens its microphone again: a louder room (RMS 1000), threshold 4000; talk at 2000 is not heard
    page_stream(sensor, np.concatenate([square(1000, 2.0), square(2000, 4.0)]))
    assert sensor.listen(2, time.monotonic() + 5, cursor=150 + 20) == 0.0
    assert (sensor.threshold, sensor.feed.streams) == (4000, 2)
    kept = sum(len(heard.chunk.pcm) // 2 for heard in sensor.feed.sound)
    assert kept <= SOUND_KEPT and sum(map(len, sensor.feed.opening)) == 2 * MIC_RATE


def test_silero_vad_hears_the_real_conversation_the_page_sends(tmp_path) -> None:
    if not speech_sample.installed():
        pytest.skip(f"{speech_sample.SAMPLE_WAV.name}: {speech_sample.INSTALL}")
    turns = speech_sample.conversation_wav(tmp_path / "conversation.wav")
    with wave.open(str(tmp_path / "conversation.wav")) as wav:
        samples = np.frombuffer(wav.readframes(wav.getnframes()), "<i2")[: int(21.5 * MIC_RATE)]  # the feed keeps 20 s
    sensor = BrowserTalkSensor()  # Silero VAD, its model loaded on enter; the feed filled by hand
    sensor.detector = SileroDetector()
    page_stream(sensor, samples)
    # listening from 2.0 s (chunk 20): the labels give 15 s (the windows from 2, 5, 8, 11 and 14 s hold
    # speech, the one from 17 s none); from 3.0 s, 12 s
    assert [talk_from_labels(turns, start, TalkRule()) for start in (2.0, 3.0)] == [15.0, 12.0]
    assert sensor.listen(1, time.monotonic() + 5, cursor=20) == 15.0
    assert sensor.listen(2, time.monotonic() + 5, cursor=30) == 12.0
    assert "talk by Silero VAD" in sensor.describe()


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
        socket.send('{"type": "level", "rms": 0.5}')  # a page sends its sound, not levels
        socket.send(sound())  # the good messages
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
        key = "web/audio"
        raw_hex = "c1"
        [[message]]
        key = "web/audio"
        type = "audio"
        robot = "someone-else"
        pcm = "AAAAAA=="
        [[message]]
        key = "web/audio"
        type = "audio"
        pcm = "AAAA"  # 3 bytes: not 16-bit samples
        [[message]]
        key = "web/frame"
        raw = "not msgpack at all"
        [[message]]
        key = "web/audio"
        type = "audio"
        pcm = "AAAAAA=="
    """)

    def status(service: str) -> ServiceStatus:
        return decode_json(robot.manami("status", service, "--json").stdout, ServiceStatus)

    sound_key, frame_key = f"manami/{robot.id}/web/audio", f"manami/{robot.id}/web/frame"
    audio = wait_until(lambda: (s := status("audio")).received.get(sound_key) and s, 20, "audio to hear the sound")
    assert (audio.dropped[sound_key], audio.received[sound_key]) == (3, 1)
    # its status names its back-end and detector, with the model's hash
    assert audio.backend.startswith("the avatar page's microphone") and SILERO_VAD.describe() in audio.backend
    assert status("range").dropped[frame_key] == 1
