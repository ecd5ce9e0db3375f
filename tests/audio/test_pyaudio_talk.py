"""The microphone back-end through real PyAudio, PortAudio and ALSA, with no sound card.

Speech is made with espeak-ng and padded with ambient noise to known lengths; an ALSA file-backed
capture device (``type file``, ``infile``) plays it into the back-end, which measures talk in 3 s
windows with Silero VAD, or with the energy rule after calibrating on the first 2 s (noise only).
"""

import shutil
import subprocess

import numpy as np
import pytest

from services.audio.backends.hardware import PyAudioTalkSensor, MicrophoneOptions
from services.audio.talk import threshold_from_ambient
from services.common.alsa_file_pcm import alsa_config_path, write_file_pcm_config
from services.common.audio_devices import AudioDeviceError
from services.learner.scoring import talk_score

RATE = 16000
WORDS = (
    "Oh hello! I really like your dance. Can you show me again? My favourite food is ice cream, "
    "and my favourite colour is blue. Tell me about your day at school."
)

pytestmark = pytest.mark.skipif(
    shutil.which("espeak-ng") is None or shutil.which("sox") is None,
    reason="espeak-ng and sox (deploy/apt-packages.txt) make the speech",
)


@pytest.fixture(scope="module")
def speech(tmp_path_factory) -> np.ndarray:
    folder = tmp_path_factory.mktemp("speech")
    wav, raw = folder / "speech.wav", folder / "speech.raw"
    subprocess.run(["espeak-ng", "-w", str(wav), WORDS], check=True, timeout=60)
    subprocess.run(
        ["sox", str(wav), "-r", str(RATE), "-c", "1", "-b", "16", "-e", "signed", "-t", "raw", str(raw)],
        check=True,
        timeout=60,
    )
    return np.fromfile(raw, dtype=np.int16)


def ambient(seconds: float, seed: int) -> np.ndarray:
    noise = np.random.default_rng(seed).normal(0.0, 30.0, int(seconds * RATE))
    return noise.astype(np.int16)


@pytest.fixture
def microphone(tmp_path, monkeypatch):
    """Returns a function writing what the microphone will hear; the device is named "mic"."""
    capture = tmp_path / "mic.raw"
    config = write_file_pcm_config(tmp_path / "asound.conf", capture=capture, playback=tmp_path / "speaker.raw")
    monkeypatch.setenv("ALSA_CONFIG_PATH", alsa_config_path(config))

    def hear(samples: np.ndarray) -> None:
        samples.astype("<i2").tofile(capture)

    return hear


@pytest.mark.parametrize("detector", ["silero", "energy"])
@pytest.mark.parametrize(("talk", "seconds", "score"), [(0.0, 0.0, 0), (4.5, 6.0, 1), (7.5, 9.0, 1), (10.5, 12.0, 2)])
@pytest.mark.process
def test_talk_length_through_pyaudio(microphone, speech, detector, talk, seconds, score):
    speech_part = np.resize(speech, int(talk * RATE))  # repeats the words when talk is longer
    calibration = ambient(2.0, seed=1)
    # Silero VAD needs no calibration: the microphone then hears the ambient part as the step's start
    heard = (calibration,) if detector == "energy" else ()
    microphone(np.concatenate((*heard, speech_part, ambient(4.0, seed=2))))
    with PyAudioTalkSensor(MicrophoneOptions(device="mic", calibration_seconds=2.0, detector=detector)) as sensor:
        if detector == "energy":
            assert sensor.threshold == pytest.approx(threshold_from_ambient(calibration, sensor.rule))
        measured = sensor.talk_seconds(step=1, timeout=10.0)
    assert measured == seconds
    assert talk_score(measured) == score


@pytest.mark.process
def test_two_steps_in_a_row_hear_what_follows(microphone, speech):
    # step 1 hears 4.5 s of talk, then the quiet window [6, 9) ends it; step 2 starts at 9 s
    first, second = np.resize(speech, int(4.5 * RATE)), np.resize(speech, int(10.5 * RATE))
    microphone(np.concatenate((ambient(2.0, 1), first, ambient(4.5, 2), second, ambient(4.0, 3))))
    with PyAudioTalkSensor(MicrophoneOptions(device="mic", calibration_seconds=2.0, detector="energy")) as sensor:
        assert sensor.talk_seconds(step=1, timeout=10.0) == 6.0
        assert sensor.talk_seconds(step=2, timeout=10.0) == 12.0


def test_unknown_device_is_named_with_the_ones_there_are(microphone):
    microphone(ambient(2.0, 1))
    with pytest.raises(AudioDeviceError, match=r"no sound input device named 'usb-mic-x'.*mic"):
        PyAudioTalkSensor(MicrophoneOptions(device="usb-mic-x")).__enter__()


def test_talk_before_entering_is_an_error():
    with pytest.raises(RuntimeError, match="not open"):
        PyAudioTalkSensor(MicrophoneOptions()).talk_seconds(step=1, timeout=1.0)
