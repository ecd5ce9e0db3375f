"""The real services (manami run ...) with every hardware back-end, each in its own process, on the
libraries' own stand-ins for the hardware: PyAudio through ALSA file devices (microphone: a raw
file of ambient noise and espeak-ng speech, heard by Silero VAD; speaker: a file of what was
played), gpiozero's mock pins (GPIOZERO_PIN_FACTORY=mock: the HC-SR04 gets no echo, the servos
MockPWMPin), and the camera back-end's OpenCV capture over an image sequence of a smiling face.
"""

import shutil
import signal
import subprocess
import sys
import time
import wave

import cv2
import numpy as np
import pytest

try:
    from services.testing import TestRobot, wait_until
except ImportError:  # the bus services and their test machinery are on another branch until merged
    TestRobot = None

from services.audio.vad import SILERO_VAD
from services.common.alsa_file_pcm import alsa_config_path, write_file_pcm_config

pytestmark = [
    pytest.mark.process,
    pytest.mark.slow,
    pytest.mark.skipif(
        TestRobot is None, reason="the bus services (services/testing.py) are not merged on this branch"
    ),
    pytest.mark.skipif(
        shutil.which("espeak-ng") is None or shutil.which("sox") is None,
        reason="espeak-ng and sox (deploy/apt-packages.txt)",
    ),
]

RATE = 16000
SENSORS_AND_ACTUATORS = ("audio", "range", "vision", "motion", "voice")


def speech(folder, seconds: float) -> np.ndarray:
    wav, raw = folder / "speech.wav", folder / "speech.raw"
    subprocess.run(
        [
            "espeak-ng",
            "-w",
            str(wav),
            "Oh hello! I really like your dance. Can you show me again? "
            "My favourite food is ice cream, and my favourite colour is blue.",
        ],
        check=True,
        timeout=60,
    )
    subprocess.run(
        ["sox", str(wav), "-r", str(RATE), "-c", "1", "-b", "16", "-e", "signed", "-t", "raw", str(raw)],
        check=True,
        timeout=60,
    )
    return np.resize(np.fromfile(raw, dtype=np.int16), int(seconds * RATE))


def ambient(seconds: float, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, 30.0, int(seconds * RATE)).astype(np.int16)


def wav_frames(path) -> bytes:
    with wave.open(str(path), "rb") as wav:
        return wav.readframes(wav.getnframes())


@pytest.fixture
def hardware_robot(tmp_path):
    from skimage import data

    robot = TestRobot(tmp_path)
    capture, playback = tmp_path / "mic.raw", tmp_path / "speaker.raw"
    alsa = write_file_pcm_config(tmp_path / "asound.conf", capture=capture, playback=playback)
    # step 1 hears 4.5 s of talk (6 s counted), step 2 10.5 s (12 s), step 3 nothing (0 s); Silero VAD,
    # the default detector, records no ambient sound to calibrate on: step 1 hears the file from its start
    np.concatenate((speech(tmp_path, 4.5), ambient(4.5, 2), speech(tmp_path, 10.5), ambient(6.0, 3))).astype(
        "<i2"
    ).tofile(capture)
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(8):
        cv2.imwrite(str(frames / f"{i:03d}.png"), data.astronaut()[:, :, ::-1])
    voices = tmp_path / "voices"
    subprocess.run([sys.executable, "-m", "services.cli", "voices", "--out", str(voices)], check=True, timeout=300)
    robot.config.write_text(
        robot.config.read_text()
        + f"""
[audio]
backend = "hardware"
[audio.options]
device = "mic"

[range]
backend = "hardware"
[range.options]
readings = 3

[vision]
backend = "hardware"
[vision.options]
device = "{frames / "%03d.png"}"
flush_frames = 0
model = "light"

[motion]
backend = "hardware"
[motion.options]
beat_seconds = 0.01

[voice]
backend = "hardware"
[voice.options]
device = "speaker"
voices_dir = "{voices}"
missing = "error"
"""
    )
    robot.env.update(
        ALSA_CONFIG_PATH=alsa_config_path(alsa),
        GPIOZERO_PIN_FACTORY="mock",
        GPIOZERO_MOCK_PIN_CLASS="mockpwmpin",
        DEEPFACE_HOME=str(tmp_path),
    )
    try:
        robot.start("router")
        yield robot, playback, voices
    finally:
        robot.stop_all()


def test_three_steps_on_the_hardware_backends(hardware_robot):
    robot, playback, voices = hardware_robot
    for name in SENSORS_AND_ACTUATORS:
        robot.start(name)
    robot.start("learner", learner__steps=3)
    wait_until(lambda: len(robot.steps()) >= 3, 60, "3 steps")
    records = robot.steps()
    # heard by Silero VAD, the microphone's default detector, whose model and hash the service logs
    assert [r.talk_seconds for r in records] == [6.0, 12.0, 0.0]
    audio_log = (robot.logs / "audio.log").read_text()
    assert "talk by Silero VAD" in audio_log and SILERO_VAD.describe() in audio_log
    assert [r.emotion for r in records] == ["happy"] * 3
    # the HC-SR04 never echoes on plain mock pins: no reading, never an old one, and the step goes on
    assert all(r.distance_cm is None and r.degraded_sensors == ("range",) for r in records)
    played = playback.read_bytes()
    for record in records:
        assert wav_frames(voices / f"{record.action}.wav") in played


def test_learner_as_a_client_of_the_robots_router(tmp_path):
    """deploy/pc.toml: the PC's learner is a Zenoh client; the robot's services are peers of the router."""
    import tomllib
    from pathlib import Path

    pc_bus = tomllib.loads((Path(__file__).resolve().parents[2] / "deploy" / "pc.toml").read_text())["bus"]
    robot = TestRobot(tmp_path)
    try:
        robot.start("router")
        for name in ("participant", *SENSORS_AND_ACTUATORS):
            robot.start(name)
        robot.start("learner", bus__mode=pc_bus["mode"], learner__steps=5)
        wait_until(lambda: len(robot.steps()) >= 5, 60, "5 steps")
        records = robot.steps()
        assert [r.step for r in records] == [1, 2, 3, 4, 5]
        assert not any(r.degraded for r in records)
    finally:
        robot.stop_all()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_a_range_service_blocked_in_a_read_stops_at_once(hardware_robot, signum):
    """The HC-SR04 on plain mock pins never echoes: asked with a 30 s timeout, range waits in the
    back-end's read until the stop cuts it short."""
    robot, _, _ = hardware_robot
    service = robot.start("range")
    robot.inject("""
        hold = 0.5
        [[message]]
        key = "learner/sense/distance"
        type = "sense"
        step = 1
        sensor = "distance"
        timeout = 30.0
    """)
    waiting = "range: step 1: 0 echoes in"
    signalled = time.monotonic()
    service.signal(signum)
    wait_until(lambda: not service.running(), 5, "range to stop")
    assert service.popen.returncode == 0, service.log_text()
    assert time.monotonic() - signalled < 5  # the read's own timeout was 30 s
    assert waiting in service.log_text(), service.log_text()  # it was in the read, and was cut short
