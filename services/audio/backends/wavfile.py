"""A WAV recording heard as if it came from the microphone (tests, demos, replaying a session)."""

from __future__ import annotations

import time
import wave
from pathlib import Path
from types import TracebackType

import numpy as np

from services.audio.talk import TalkMeter, TalkRule, threshold_from_ambient
from services.common.options import OptionError, positive


class WavFileTalkSensor:
    """Talk length from a WAV file, with the microphone's rules (services.audio.talk).

    The file is one continuous recording: its first ``calibration_seconds`` are the ambient sound
    that sets the threshold, and each step goes on listening where the previous one stopped. After
    the end of the file there is silence, or the recording starts again after the calibration part
    when ``loop`` is true.

    Options (``[audio.options]``):
      path                 the WAV file (16-bit PCM; stereo is averaged to mono), required
      calibration_seconds  2.0
      threshold_factor, min_threshold, window_seconds, min_voiced_seconds, max_seconds
                           as for the microphone (PyAudioTalkSensor)
      loop                 start again after the end, false
      realtime             take as long as the recording lasts, as a microphone does, false
      chunk_seconds        0.1
    """

    def __init__(
        self,
        path: str = "",
        calibration_seconds: float = 2.0,
        threshold_factor: float = 4.0,
        min_threshold: float = 100.0,
        window_seconds: float = 3.0,
        min_voiced_seconds: float = 0.3,
        max_seconds: float = 60.0,
        loop: bool = False,
        realtime: bool = False,
        chunk_seconds: float = 0.1,
    ) -> None:
        owner = "audio (wav)"
        if not path:
            raise OptionError(f"{owner}: option 'path' must name a WAV file")
        self.path = Path(path)
        self.samples, rate = read_wav_mono(self.path)
        self.rule = TalkRule.from_options(
            rate,
            window_seconds=window_seconds,
            min_voiced_seconds=min_voiced_seconds,
            max_seconds=max_seconds,
            threshold_factor=threshold_factor,
            min_threshold=min_threshold,
        )
        self.calibration_length = int(round(positive(owner, "calibration_seconds", calibration_seconds) * rate))
        if self.calibration_length >= len(self.samples):
            raise OptionError(
                f"{owner}: {self.path} lasts {len(self.samples) / rate:.2f} s, not more than "
                f"option 'calibration_seconds' {calibration_seconds}"
            )
        self.chunk = max(1, int(round(positive(owner, "chunk_seconds", chunk_seconds) * rate)))
        self.loop = bool(loop)
        self.realtime = bool(realtime)
        self.threshold: float | None = None
        self.position = 0

    def __enter__(self) -> WavFileTalkSensor:
        self.threshold = threshold_from_ambient(self.samples[: self.calibration_length], self.rule)
        self.position = self.calibration_length
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.threshold = None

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
        if self.threshold is None:
            raise RuntimeError("audio: the WAV source is not open (use the back-end as a context manager)")
        meter = TalkMeter(self.threshold, self.rule)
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
