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
from protocol.codec import MAX_PAYLOAD, BadPayload, decode_checked, decode_json, encode
from protocol.messages import MIC_RATE, AvatarDone, CameraFrame, LearnerTables, Marker, MicAudio, ServiceStatus
from services.audio import speech_sample
from services.audio.backends.browser import BrowserTalkSensor
from services.audio.talk import TalkRule, talk_from_labels, TalkOptions
from services.audio.vad import SILERO_VAD, SileroDetector
from services.learner.algorithms import make_learner
from services.learner.persistence import load_learner
from services.learner.step import settle_step
from services.range.backends.browser import pinhole_distance_cm
from services.sim.offline import run_offline_session
from services.testing import TestRobot, step_record, wait_until
from services.up.processes import free_port
from services.web.core import (
    AUDIO_BURST,
    AUDIO_RATE,
    ConsoleView,
    PageGate,
    TokenBucket,
    control_from_console,
    token_ok,
)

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


def test_the_console_view_shows_the_tables_the_learner_puts_and_a_late_answer_never_undoes_newer_ones() -> None:
    catalogue = load_catalogue()
    learner = make_learner("frac", catalogue=catalogue, seed=5)
    view = ConsoleView(catalogue)
    assert view.snapshot()["q"] == [] and view.snapshot()["learned"] is None  # nothing heard yet
    asked = view.tables_heard  # the console's get of the tables goes out now (the learner came up)
    answer = decode_checked(encode(learner.shown("r1")), LearnerTables)  # its answer: the tables before step 1
    record = settle_step(learner, learner.choose(), 12.0, 30.0, None, robot="r1")
    view.on_record(record)
    view.on_tables(decode_checked(encode(learner.shown("r1")), LearnerTables))  # put after step 1
    view.on_tables(answer, asked)  # the get's answer comes after: older, dropped
    shown = view.snapshot()
    # by hand: Q(S, c) = alpha * r = 0.9 r (all zeros before, gamma * 0); R(c, tau=0) = C_m = 15, the
    # others' timers at their cap t_s = 3: R = 0; what FRAC ranks in S' is Q(S', .) - R
    c, s, s2 = record.category, record.state, record.next_state
    assert shown["learned"] == {"algorithm": "frac", "step": 1, "state": s2}
    assert shown["q"][s][c] == round(0.9 * record.reward, 3)
    assert sum(abs(v) for row in shown["q"] for v in row) == abs(round(0.9 * record.reward, 3))
    assert shown["r"] == [15.0 if k == c else 0.0 for k in range(len(catalogue.categories))]
    assert shown["values"] == [round(shown["q"][s2][k] - shown["r"][k], 3) for k in range(len(catalogue.categories))]
    assert shown["columns"] == list(catalogue.categories)
    assert shown["step"]["step"] == 1 and shown["step"]["category"] == catalogue.categories[c]
    json.dumps(shown)  # what the console is sent
    # a console opened later (after the learner resumed): a get's answer alone shows the same tables
    late = ConsoleView(catalogue)
    late.on_tables(decode_checked(encode(learner.shown("r1")), LearnerTables), late.tables_heard)
    assert {k: late.snapshot()[k] for k in ("q", "r", "values", "learned")} == {
        k: shown[k] for k in ("q", "r", "values", "learned")
    }


def test_the_console_flags_a_marker_that_looks_like_personal_data() -> None:
    view = ConsoleView(load_catalogue())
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
    budget = TokenBucket(rate=17600, burst=16000, clock=clock)
    assert budget.take(16000) and not budget.take(1)  # a full second at once, then nothing more
    clock.now = 0.5  # half a second: 8800 samples back
    assert budget.take(8800) and not budget.take(1)
    clock.now = 60.0  # a minute idle: never more than the burst
    assert budget.take(16000) and not budget.take(1)
    # through the gate: ten 0.1 s chunks at once pass, the eleventh is refused, 0.1 s later one passes again
    clock.now = 0.0
    gate = PageGate("r1", budget=TokenBucket(AUDIO_RATE, AUDIO_BURST, clock=clock))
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
    sensor = BrowserTalkSensor(TalkOptions(detector="energy"))  # not entered: no session, the feed filled by hand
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
    sensor = BrowserTalkSensor(TalkOptions())  # Silero VAD, its model loaded on enter; the feed filled by hand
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
def test_the_web_service_refuses_strangers_sockets_and_drops_and_counts_bad_messages(robot: TestRobot) -> None:
    """One web service, a websockets client (no browser): the sockets' refusals (a wrong or missing
    token, a foreign Origin with the right token, one socket too many: 403s and a 503 with their
    reasons), a flood closed with 1008, and what is dropped and counted, by key."""
    import contextlib
    import urllib.error
    import urllib.request

    from websockets.exceptions import ConnectionClosed, InvalidStatus
    from websockets.sync.client import connect

    port = free_port()
    robot.start("web", web__listen=f"127.0.0.1:{port}", web__token="s3cret", web__avatar_token="av4tar")
    base, ws = f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}"

    def refused(url: str, origin: str | None = None) -> tuple[int, str]:
        with pytest.raises(InvalidStatus) as caught:
            connect(url, origin=origin).close()  # type: ignore[arg-type]
        return caught.value.response.status_code, caught.value.response.body.decode()

    for page in ("/", "/page.json", "/?token=s3cret"):  # the console's token is not the avatar page's
        with pytest.raises(urllib.error.HTTPError) as page_refused:
            urllib.request.urlopen(base + page, timeout=10)
        assert page_refused.value.code == 403 and b"needs its own token" in page_refused.value.read()
    assert json.loads(urllib.request.urlopen(f"{base}/page.json?token=av4tar", timeout=10).read())["robot"] == robot.id
    assert refused(f"{ws}/ws/avatar") == (403, "the avatar socket needs its token: a wrong or missing one")
    foreign = (
        403,
        f"Origin 'http://evil.example:{port}' is not this server's ({base}): a page of another site",
    )
    assert refused(f"{ws}/ws/avatar?token=av4tar", origin=f"http://evil.example:{port}") == foreign
    assert refused(f"{ws}/ws/console?token=s3cret", origin=f"http://evil.example:{port}") == foreign
    assert refused(f"{ws}/ws/console?token=wrong")[0] == 403
    with connect(f"{ws}/ws/avatar?token=av4tar", max_size=None) as socket:  # a program, no Origin: the token
        socket.send(frame(jpeg=b"\xff\xd8" + bytes(100_000)))  # over the bus's limit
        socket.send("{not json")
        socket.send('{"type": "level", "rms": 0.5}')  # a page sends its sound, not levels
        socket.send(sound())  # the good messages
        socket.send(frame())
    with connect(f"{ws}/ws/console?token=s3cret", origin=base) as console:  # a page of this server's own
        state = json.loads(console.recv(timeout=10))
        assert state["step"] is None and state["alive"]["avatar"] is False
        console.send(b"\x00binary")
        console.send('{"command": "dance"}')
    with contextlib.ExitStack() as pages:  # four pages open (localhost is this loopback server's name too)
        for _ in range(4):
            pages.enter_context(connect(f"{ws}/ws/avatar?token=av4tar", origin=f"http://localhost:{port}"))
        assert refused(f"{ws}/ws/avatar?token=av4tar") == (503, "4 avatar sockets are open already, 4 at most")

    def status() -> ServiceStatus:
        return decode_json(robot.manami("status", "web", "--json").stdout, ServiceStatus)

    def all_counted() -> ServiceStatus | None:
        s = status()
        return s if s.dropped.get("ws/console") == 2 and s.dropped.get("ws/avatar/refused") == 3 else None

    counted = wait_until(all_counted, 20, "the drops to be counted")
    assert counted.dropped["ws/avatar"] == 3 and counted.received["ws/avatar"] == 2
    assert counted.dropped["ws/console/refused"] == 2
    assert msgspec.to_builtins(counted)["service"] == "web"
    # a flood: 120 at once, 60 a second, then closed once its drops outrun the rate by another 120
    with connect(f"{ws}/ws/avatar?token=av4tar") as flood:
        with pytest.raises(ConnectionClosed) as closed:
            for _ in range(2000):
                flood.send("{}")
            flood.recv(timeout=10)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
    assert closed.value.rcvd.reason == "over twice the avatar socket's 60 messages a second"
    web_log = (robot.logs / "web.log").read_text()
    assert "ws/avatar/refused: a socket from 127.0.0.1: the avatar socket needs its token" in web_log
    assert "av4tar" not in web_log and "s3cret" not in web_log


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


@pytest.mark.process
def test_a_console_shows_the_tables_of_a_resumed_learner_whenever_it_is_opened(robot: TestRobot) -> None:
    """The console's feed holds the learner's tables as the learner answers them: opened before the
    learner came up (resumed at step 5, its page never open so no step is taken) and after."""
    from websockets.sync.client import connect

    run_offline_session("frac", steps=5, seed=0, data_dir=robot.data)  # five steps, logged and saved
    saved = load_learner(robot.data / "learner-frac.json")
    expected = {
        "q": [[round(v, 3) for v in row] for row in saved.q.tolist()],
        "r": [round(saved.r_value(c), 3) for c in range(saved.catalogue.n_categories)],
        "learned": {"algorithm": "frac", "step": 5, "state": saved.state},
    }
    port = free_port()
    robot.start("web", web__listen=f"127.0.0.1:{port}", web__token="s3cret")
    feed = f"ws://127.0.0.1:{port}/ws/console?token=s3cret"
    with connect(feed) as early:
        assert json.loads(early.recv(timeout=10))["learned"] is None  # no learner yet
        robot.start("learner", learner__begin_with=["avatar"], learner__wait_for=[])
        while (state := json.loads(early.recv(timeout=20)))["learned"] is None:
            pass
    assert {k: state[k] for k in expected} == expected and state["step"] is None  # no step heard: resumed
    with connect(feed) as late:  # opened after: the tables at once
        state = json.loads(late.recv(timeout=10))
    assert {k: state[k] for k in expected} == expected
    assert "waiting for" in robot.processes[-1].log_text()  # the learner took no step meanwhile
