"""The WAV-file talk source: one recording heard step after step with the microphone's rules.

These square waves are not speech: they test the energy rule (``detector = "energy"``), whose
thresholds are known exactly; tests/audio/test_vad.py hears real speech with Silero VAD."""

import wave

import numpy as np
import pytest

from services.audio.backends.wavfile import WavFileTalkSensor, WavOptions
from services.common.options import OptionError

RATE = 16000


def square(amplitude: int, seconds: float) -> np.ndarray:
    n = int(round(seconds * RATE))
    return np.where(np.arange(n) % 2 == 0, amplitude, -amplitude).astype(np.int16)


def write_wav(path, samples: np.ndarray, channels: int = 1, width: int = 2) -> str:
    with wave.open(str(path), "wb") as wav:
        wav.setnchannels(channels)
        wav.setsampwidth(width)
        wav.setframerate(RATE)
        wav.writeframes(samples.astype("<i2").tobytes() if width == 2 else samples.astype(np.uint8).tobytes())
    return str(path)


def recording() -> np.ndarray:
    # 2 s ambient (threshold 4 x 50 = 200), talk 4 s, quiet 5 s, talk 10 s, quiet after the end
    return np.concatenate((square(50, 2), square(1000, 4), square(50, 5), square(1000, 10), square(50, 1)))


def test_steps_follow_the_recording(tmp_path):
    path = write_wav(tmp_path / "session.wav", recording())
    with WavFileTalkSensor(WavOptions(detector="energy", path=path)) as sensor:
        assert sensor.threshold == pytest.approx(200.0)
        # step 1: [0,3) talk, [3,6) 1 s of talk, [6,9) quiet -> 6 s; talk 2 starts at 9 s
        assert sensor.talk_seconds(step=1, timeout=5.0) == 6.0
        # step 2: 10 s of talk: three whole windows and 1 s of the fourth -> 12 s
        assert sensor.talk_seconds(step=2, timeout=5.0) == 12.0
        assert sensor.talk_seconds(step=3, timeout=5.0) == 0.0


def test_loop_starts_again_after_calibration(tmp_path):
    path = write_wav(tmp_path / "talk.wav", np.concatenate((square(50, 2), square(1000, 4), square(50, 5))))
    with WavFileTalkSensor(WavOptions(detector="energy", path=path, loop=True)) as sensor:
        assert [sensor.talk_seconds(step=s, timeout=5.0) for s in (1, 2)] == [6.0, 6.0]


def test_stereo_is_averaged(tmp_path):
    mono = recording()
    stereo = np.stack((mono, mono), axis=1).reshape(-1)
    with WavFileTalkSensor(
        WavOptions(detector="energy", path=write_wav(tmp_path / "stereo.wav", stereo, channels=2))
    ) as sensor:
        assert sensor.talk_seconds(step=1, timeout=5.0) == 6.0


def test_realtime_takes_as_long_as_the_recording(tmp_path):
    import time

    path = write_wav(tmp_path / "short.wav", np.concatenate((square(50, 0.5), square(1000, 0.2))))
    with WavFileTalkSensor(
        WavOptions(
            detector="energy",
            path=path,
            calibration_seconds=0.5,
            window_seconds=0.3,
            min_voiced_seconds=0.1,
            max_seconds=0.3,
            realtime=True,
            chunk_seconds=0.05,
        )
    ) as sensor:
        start = time.monotonic()
        assert sensor.talk_seconds(step=1, timeout=5.0) == 0.3
        assert time.monotonic() - start >= 0.25


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: str(p / "missing.wav"), "cannot read"),
        (lambda p: write_wav(p / "eight.wav", np.full(RATE * 3, 128), width=1), "8-bit"),
        (lambda p: write_wav(p / "short.wav", square(50, 1.0)), "calibration_seconds"),
        (lambda p: "", "'path'"),
    ],
)
def test_bad_files_are_named(tmp_path, make, message):
    with pytest.raises(OptionError, match=message):
        WavFileTalkSensor(WavOptions(detector="energy", path=make(tmp_path)))


def test_timeout_before_a_whole_window_gives_no_reading(tmp_path):
    path = write_wav(tmp_path / "talk.wav", np.concatenate((square(50, 0.5), square(1000, 5.0))))
    with WavFileTalkSensor(
        WavOptions(detector="energy", path=path, calibration_seconds=0.5, realtime=True, chunk_seconds=0.05)
    ) as sensor:
        assert sensor.talk_seconds(step=1, timeout=0.2) is None  # 0.2 s heard of a 3 s window


def test_timeout_while_talking_gives_the_talk_so_far(tmp_path):
    path = write_wav(tmp_path / "talk.wav", np.concatenate((square(50, 0.5), square(1000, 5.0))))
    with WavFileTalkSensor(
        WavOptions(
            detector="energy",
            path=path,
            calibration_seconds=0.5,
            window_seconds=0.3,
            min_voiced_seconds=0.1,
            realtime=True,
            chunk_seconds=0.05,
        )
    ) as sensor:
        talk = sensor.talk_seconds(step=1, timeout=1.0)  # still talking at the timeout
        # whole windows of 0.3 s heard by then: at most 3 in 1 s of real time, never the full 5 s
        assert talk is not None and round(talk / 0.3, 6) in (1.0, 2.0, 3.0)
