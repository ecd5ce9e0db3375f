"""A WAV recording heard as if it came from the microphone (tests, demos, replaying a session)."""

from __future__ import annotations

import time
import wave
from pathlib import Path
from types import TracebackType
from typing import ClassVar

import msgspec
import numpy as np

from services.audio.talk import (
    EnergyDetector,
    TalkMeter,
    TalkOptions,
    TalkRule,
    VoiceDetector,
    detector_choice,
    open_detector,
)
from services.audio.vad import SAMPLE_RATE as VAD_RATE
from services.audio.vad import resample
from services.common.options import OptionError, Positive


class WavOptions(TalkOptions, frozen=True):
    """The WAV file's options: the talk options and the file."""

    #: the WAV file (16-bit PCM; stereo is averaged to mono), required
    path: str = ""
    #: start again after the end
    loop: bool = False
    #: take as long as the recording lasts, as a microphone does
    realtime: bool = False
    #: one read from the file, seconds
    chunk_seconds: Positive = 0.1


class WavFileTalkSensor:
    """Talk length from a WAV file, with the microphone's rules (services.audio.talk).

    The file is one continuous recording: its first ``calibration_seconds`` are the ambient sound
    (that sets the energy rule's threshold; skipped by Silero VAD alike, so both detectors hear the
    same steps), and each step goes on listening where the previous one stopped. After the end of
    the file there is silence, or the recording starts again after the calibration part when
    ``loop`` is true. For Silero VAD a file not at 16 kHz is resampled to it once, when it is read.

    Options (``[audio.options]``): ``WavOptions``, each documented there.
    """

    Options: ClassVar[type[msgspec.Struct]] = WavOptions

    def __init__(self, options: WavOptions) -> None:
        owner = "audio (wav)"
        if not options.path:
            raise OptionError(f"{owner}: option 'path' must name a WAV file")
        self.detector_name = detector_choice(owner, options.detector)
        self.vad_threshold = options.vad_threshold
        self.path = Path(options.path)
        self.samples, rate = read_wav_mono(self.path)
        self.file_rate = rate
        if self.detector_name == "silero" and rate != VAD_RATE:
            self.samples, rate = resample(self.samples, rate, VAD_RATE), VAD_RATE
        self.rule = TalkRule.from_options(rate, options)
        self.calibration_length = int(round(options.calibration_seconds * rate))
        if self.calibration_length >= len(self.samples):
            raise OptionError(
                f"{owner}: {self.path} lasts {len(self.samples) / rate:.2f} s, not more than "
                f"option 'calibration_seconds' {options.calibration_seconds}"
            )
        self.chunk = max(1, int(round(options.chunk_seconds * rate)))
        self.loop = options.loop
        self.realtime = options.realtime
        self.threshold: float | None = None  # the energy rule's, once calibrated
        self.detector: VoiceDetector | None = None
        self.position = 0

    def __enter__(self) -> WavFileTalkSensor:
        self.detector = open_detector(
            self.detector_name, self.rule, self.vad_threshold, lambda: self.samples[: self.calibration_length]
        )
        if isinstance(self.detector, EnergyDetector):
            self.threshold = self.detector.threshold
        self.position = self.calibration_length
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.threshold = None
        self.detector = None

    def describe(self) -> str:
        heard = f"{self.file_rate} Hz" + (
            f", heard at {self.rule.sample_rate} Hz" if self.file_rate != self.rule.sample_rate else ""
        )
        found = "not open" if self.detector is None else self.detector.describe()
        return f"WAV file {self.path} ({heard}); talk by {found}"

    def _next_chunk(self) -> np.ndarray:
        if self.position >= len(self.samples):
            if not self.loop:
                return np.zeros(self.chunk, dtype=np.int16)
            self.position = self.calibration_length
        chunk = self.samples[self.position : self.position + self.chunk]
        self.position += len(chunk)
        return chunk

    def talk_seconds(self, step: int, timeout: float) -> float | None:
        """Like the microphone's; with ``realtime`` the timeout can cut listening short."""
        if self.detector is None:
            raise RuntimeError("audio: the WAV source is not open (use the back-end as a context manager)")
        meter = TalkMeter(self.detector, self.rule)
        start = time.monotonic()
        deadline = start + timeout
        while True:
            chunk = self._next_chunk()
            if self.realtime:
                time.sleep(
                    max(0.0, start + (meter.samples_heard + len(chunk)) / self.rule.sample_rate - time.monotonic())
                )
            if meter.feed(chunk):
                return meter.talk_seconds
            if time.monotonic() >= deadline:
                # as the microphone: the talk so far, or no reading before one whole window
                return meter.talk_seconds if meter.talk_windows else None


def read_wav_mono(path: Path) -> tuple[np.ndarray, int]:
    """16-bit samples of a PCM WAV file as one channel, and its sample rate."""
    try:
        with wave.open(str(path), "rb") as wav:
            width, channels, rate = wav.getsampwidth(), wav.getnchannels(), wav.getframerate()
            data = wav.readframes(wav.getnframes())
    except (OSError, EOFError, wave.Error) as exc:
        raise OptionError(f"audio (wav): cannot read {path} as a WAV file: {exc}") from None
    if width != 2:
        raise OptionError(f"audio (wav): {path} has {8 * width}-bit samples; 16-bit PCM is needed")
    samples = np.frombuffer(data, dtype="<i2")
    if channels > 1:
        samples = samples.reshape(-1, channels).mean(axis=1).astype(np.int16)
    return samples.astype(np.int16), rate
