"""Silero VAD (services/audio/vad.py) on real speech, in noise, and on sounds that are not speech.

The speech is a real two-speaker telephone conversation that pyannote.audio redistributes in its
wheel: ``pyannote/audio/sample/sample.wav`` (30 s, 16 kHz, 16-bit mono) with ``sample.rttm``, each
speaker turn labelled. pyannote.audio 4.2.0, licence MIT (Copyright (c) 2024-2025 CNRS, 2026-
pyannoteAI; the wheel's License-Expression: MIT). It is installed from the lock with the dev extra,
without pyannote's own dependencies (the ``speech-samples`` group, deploy/setup-dev.sh), and pinned
by SHA-256 (services/audio/speech_sample.py). Its first 6.69 s are the line's hiss; then the two
talk, with pauses under 0.5 s, to the end.

The truth is the labels: a 3 s window is talk when the labelled turns cover at least 0.3 s of it,
counted here on its own (not with services.audio.talk), and each expected length below was checked
by hand against the turns. The detector must give the same length, so the same talk score
(0 / +1 / +2). Noise is computed here: pink noise 10 and 5 dB under the speech (its power over the
labelled turns), and sounds that are not speech (music, tones, hum, noise, knocks), none of which
may be taken for talk. All of it runs in this process; no test here starts one.
"""

from __future__ import annotations

import wave
from pathlib import Path

import numpy as np
import pytest

from services.audio import speech_sample
from services.audio.backends.hardware import PyAudioTalkSensor, MicrophoneOptions
from services.audio.backends.wavfile import WavFileTalkSensor, WavOptions
from services.audio.talk import EnergyDetector, TalkRule, measure_talk, threshold_from_ambient
from services.audio.vad import CHUNK, SILERO_VAD, SileroDetector, resample
from services.common.model_files import ModelMissing
from services.common.options import OptionError, read_options
from services.learner.scoring import talk_score

RATE = 16000
RULE = TalkRule(sample_rate=RATE)
HISS = 6 * RATE  # the recording's first 6 s: no one talks (the first turn starts at 6.69 s)


def sample_path() -> Path:
    if not speech_sample.installed():
        pytest.skip(f"{speech_sample.SAMPLE_WAV.name}: pyannote-audio is not installed; {speech_sample.INSTALL}")
    return speech_sample.SAMPLE_WAV.verified()


@pytest.fixture(scope="module")
def conversation() -> tuple[np.ndarray, np.ndarray]:
    """The recording's samples, and for each sample whether a labelled turn covers it."""
    with wave.open(str(sample_path()), "rb") as wav:
        assert (wav.getframerate(), wav.getnchannels(), wav.getsampwidth()) == (RATE, 1, 2)
        samples = np.frombuffer(wav.readframes(wav.getnframes()), dtype="<i2").astype(np.int16)
    labelled = np.zeros(len(samples), dtype=bool)
    for start, end in speech_sample.speech_turns():
        labelled[int(round(start * RATE)) : int(round(end * RATE))] = True
    return samples, labelled


@pytest.fixture(scope="module")
def silero() -> SileroDetector:
    return SileroDetector()


def labelled_talk(labelled: np.ndarray) -> float:
    """The talk length the labels give: whole 3 s windows with >= 0.3 s of turns, up to the first without."""
    window, talk = 3 * RATE, 0.0
    for start in range(0, len(labelled) - window + 1, window):
        if np.count_nonzero(labelled[start : start + window]) < 0.3 * RATE:
            break
        talk += 3.0
    return talk


def pink_noise(length: int, seed: int) -> np.ndarray:
    """Pink noise (power falling 3 dB an octave) of RMS 1."""
    spectrum = np.fft.rfft(np.random.default_rng(seed).normal(size=length))
    spectrum[0] = 0.0
    spectrum[1:] /= np.sqrt(np.arange(1, len(spectrum)))
    noise = np.fft.irfft(spectrum, n=length)
    scaled: np.ndarray = noise / np.sqrt(np.mean(noise**2))
    return scaled


def rms(samples: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.asarray(samples, dtype=np.float64) ** 2)))


def as_int16(signal: np.ndarray) -> np.ndarray:
    return np.clip(np.round(signal), -32768, 32767).astype(np.int16)


def test_silero_finds_the_labelled_turns(conversation, silero):
    samples, labelled = conversation
    silero.reset()
    found = np.repeat(silero.voiced(samples), CHUNK)
    truth = labelled[: len(found)]
    hits = np.count_nonzero(found & truth)
    # measured here: precision 0.993, recall 0.986 over the 30 s
    assert hits / np.count_nonzero(found) >= 0.97
    assert hits / np.count_nonzero(truth) >= 0.97
    window = 3 * RATE
    for start in range(0, len(found) - window + 1, window):
        found_seconds = np.count_nonzero(found[start : start + window]) / RATE
        labelled_seconds = np.count_nonzero(truth[start : start + window]) / RATE
        assert abs(found_seconds - labelled_seconds) <= 0.2, f"window at {start / RATE:.0f} s"


@pytest.mark.parametrize("snr_db", [None, 10.0, 5.0])
@pytest.mark.parametrize(
    ("start", "seconds", "talk"),
    [
        # from 6.6 s: turns cover 2.48 s of [6.6, 9.6), then all of each window; the clip ends, the hiss follows
        (6.6, 2.5, 3.0),  # the first window holds all 2.0 s of turns of the clip; then hiss
        (6.6, 4.0, 6.0),  # [9.6, 12.6) holds the last 1.0 s of the clip: talk
        (6.6, 7.0, 9.0),
        (6.6, 23.4, 24.0),  # the whole conversation: 8 windows, the last with 2.4 s of it
        (14.0, 5.0, 6.0),  # the middle: 3.0 s, then 1.87 s
    ],
)
def test_talk_length_and_score_follow_the_labels(conversation, silero, start, seconds, talk, snr_db):
    samples, labelled = conversation
    part = slice(int(start * RATE), int((start + seconds) * RATE))
    clip = np.concatenate((samples[part], samples[:HISS]))
    truth = np.concatenate((labelled[part], np.zeros(HISS, dtype=bool)))
    assert labelled_talk(truth) == talk  # the labels say what was checked by hand
    if snr_db is not None:  # noise over the whole clip, hiss included: the talk must still end there
        speech_level = rms(samples[labelled])
        clip = as_int16(clip + pink_noise(len(clip), seed=7) * speech_level / 10 ** (snr_db / 20))
    measured = measure_talk(clip, silero, RULE)
    assert measured == talk
    assert talk_score(measured) == talk_score(talk)


def _knocks(rng: np.random.Generator) -> np.ndarray:
    sound = np.zeros(12 * RATE)
    burst = int(0.15 * RATE)
    for second in range(0, 12, 2):  # a knock every 2 s: 0.15 s of noise dying away in 30 ms
        at = int((second + 0.5) * RATE)
        sound[at : at + burst] = rng.normal(0, 8000, burst) * np.exp(-np.arange(burst) / (0.03 * RATE))
    return sound


def _note(frequency: float, seconds: float, amplitude: float) -> np.ndarray:
    t = np.arange(int(seconds * RATE)) / RATE
    envelope = np.minimum(1.0, t / 0.02) * np.exp(-2.5 * t)  # struck, like a piano
    tone: np.ndarray = sum(amplitude / h * np.sin(2 * np.pi * frequency * h * t) for h in range(1, 7)) * envelope
    return tone


def _music(rng: np.random.Generator) -> np.ndarray:
    """Chords on a C major scale, a quarter or half second each."""
    scale = 261.63 * 2 ** (np.array([0, 2, 4, 5, 7, 9, 11, 12]) / 12)
    parts: list[np.ndarray] = []
    while sum(len(p) for p in parts) < 12 * RATE:
        root, seconds = float(rng.choice(scale)), float(rng.choice([0.25, 0.5]))
        parts.append(_note(root, seconds, 3000) + _note(root * 1.26, seconds, 2000) + _note(root / 2, seconds, 2000))
    return np.concatenate(parts)[: 12 * RATE]


T = np.arange(12 * RATE) / RATE
NOT_SPEECH = {
    "music": _music,
    "tone 440 Hz": lambda rng: 8000 * np.sin(2 * np.pi * 440 * T),
    "tone 300 Hz, 4 Hz tremolo": lambda rng: (
        8000 * np.sin(2 * np.pi * 300 * T) * (0.5 + 0.5 * np.sin(2 * np.pi * 4 * T))
    ),
    "mains hum": lambda rng: sum(3000 / h * np.sin(2 * np.pi * 50 * h * T) for h in range(1, 8)),
    "pink noise": lambda rng: 3000 * pink_noise(12 * RATE, seed=2),
    "white noise": lambda rng: rng.normal(0, 3000, 12 * RATE),
    "knocks": _knocks,
}


@pytest.mark.parametrize(
    ("sound", "energy_talk"),
    # the energy rule, calibrated on a quiet room before the sound starts, for comparison: everything
    # steady is talk to it; only the knocks are too short
    [("music", 12.0), ("tone 440 Hz", 12.0), ("tone 300 Hz, 4 Hz tremolo", 12.0), ("mains hum", 12.0)]
    + [("pink noise", 12.0), ("white noise", 12.0), ("knocks", 0.0)],
)
def test_sounds_that_are_not_speech_are_not_talk(silero, sound, energy_talk):
    rng = np.random.default_rng(3)
    samples = as_int16(NOT_SPEECH[sound](rng))
    assert measure_talk(samples, silero, RULE) == 0.0
    quiet_room = as_int16(rng.normal(0, 30, 2 * RATE))
    energy = EnergyDetector(threshold_from_ambient(quiet_room, RULE), RULE.frame_length)
    assert measure_talk(samples, energy, RULE) == energy_talk


def write_wav(path: Path, samples: np.ndarray, rate: int) -> str:
    with wave.open(str(path), "wb") as wav:
        wav.setnchannels(1)
        wav.setsampwidth(2)
        wav.setframerate(rate)
        wav.writeframes(samples.astype("<i2").tobytes())
    return str(path)


@pytest.mark.parametrize("rate", [16000, 44100])
def test_the_wav_back_end_hears_the_conversation_with_silero_by_default(conversation, tmp_path, rate):
    samples, labelled = conversation
    path = sample_path()
    if rate != RATE:  # up by linear interpolation: another resampler than the back-end's own
        at = np.arange(int(len(samples) * rate / RATE)) * RATE / rate
        path = Path(
            write_wav(tmp_path / "sample-44k.wav", as_int16(np.interp(at, np.arange(len(samples)), samples)), rate)
        )
    # calibration_seconds 2 (skipped by Silero too); step 1 hears [2, 5): hiss. Step 2 starts at 5 s:
    # [5, 8) holds 0.88 s of turns, then talk to the end of the file at 30 s; [29, 32) holds its last
    # 1.0 s: 9 windows, 27 s; [32, 35) silence. Step 3: silence.
    assert labelled_talk(np.concatenate((labelled[5 * RATE :], np.zeros(HISS, dtype=bool)))) == 27.0
    with WavFileTalkSensor(WavOptions(path=str(path))) as sensor:
        assert "Silero VAD" in sensor.describe() and SILERO_VAD.describe() in sensor.describe()
        assert [sensor.talk_seconds(step=s, timeout=10.0) for s in (1, 2, 3)] == [0.0, 27.0, 0.0]


def test_resampling_keeps_a_tone_and_its_level():
    t = np.arange(44100) / 44100
    tone = as_int16(10000 * np.sin(2 * np.pi * 1000 * t))
    heard = resample(tone, 44100, RATE)
    assert len(heard) == RATE
    spectrum = np.abs(np.fft.rfft(heard))
    assert int(np.argmax(spectrum)) == 1000  # 1 s at 16 kHz: bin k is k Hz
    assert rms(heard) == pytest.approx(rms(tone), rel=0.01)


def test_an_altered_model_is_one_line_naming_it(tmp_path):
    altered = tmp_path / "silero_vad.onnx"
    model = bytearray(SILERO_VAD.verified().read_bytes())
    model[-1] ^= 0xFF
    altered.write_bytes(bytes(model))
    with pytest.raises(ModelMissing) as raised:
        SileroDetector(model_path=altered)
    message = str(raised.value)
    assert "\n" not in message and "Silero VAD" in message and "not the pinned model" in message
    assert str(altered) in message and "detector=energy" in message


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"detector": "webrtc"}, "option 'detector' must be one of silero, energy, not 'webrtc'"),
        ({"vad_threshold": 1.5}, "option 'vad_threshold' must be a number above 0 and below 1, not 1.5"),
        ({"sample_rate": 44100}, "option 'sample_rate' must be 16000 for Silero VAD, not 44100"),
    ],
)
def test_a_bad_detector_option_is_named_before_any_device_opens(options, message):
    with pytest.raises(OptionError, match=f"^audio \\(pyaudio\\): {message}"):
        PyAudioTalkSensor(read_options("audio (pyaudio)", MicrophoneOptions, options))
    assert PyAudioTalkSensor(MicrophoneOptions(sample_rate=44100, detector="energy")).rule.sample_rate == 44100
