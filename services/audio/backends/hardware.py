"""The robot's microphone through PyAudio (a USB microphone on the Raspberry Pi)."""

from __future__ import annotations

import logging
import time
from types import TracebackType
from typing import Any

import numpy as np

from services.audio.talk import TalkMeter, TalkRule, threshold_from_ambient
from services.common.audio_devices import find_device, open_pyaudio
from services.common.options import device_choice, positive, whole

log = logging.getLogger(__name__)


class PyAudioTalkSensor:
    """Talk length from a microphone: calibrates on ambient sound at start, then 3 s windows.

    Options (``[audio.options]``):
      device               PortAudio device index or (part of) its name; default: system default
      sample_rate          Hz, 16000
      chunk_seconds        one read from the device, 0.1 s
      calibration_seconds  ambient sound recorded at start to set the threshold, 2.0 s (stay quiet)
      threshold_factor     threshold = factor x loud end of ambient levels, 4.0
      min_threshold        lowest threshold (RMS of 16-bit samples), 100
      window_seconds       3.0 (the paper's window)
      min_voiced_seconds   sound over the threshold a window needs to count as talk, 0.3 s
      max_seconds          stop listening after this much talk, 60 s

    The stream runs only while listening, so a step never hears sound from before it. When the
    timeout comes first, the talk counted so far is returned (the person was still talking);
    ``None`` when not even one whole window was heard by then.
    """

    def __init__(
        self,
        device: int | str | None = None,
        sample_rate: int = 16000,
        chunk_seconds: float = 0.1,
        calibration_seconds: float = 2.0,
        threshold_factor: float = 4.0,
        min_threshold: float = 100.0,
        window_seconds: float = 3.0,
        min_voiced_seconds: float = 0.3,
        max_seconds: float = 60.0,
    ) -> None:
        owner = "audio (pyaudio)"
        self.device = device_choice(owner, "device", device)
        whole(owner, "sample_rate", sample_rate, low=8000)
        self.rule = TalkRule.from_options(
            sample_rate,
            window_seconds=window_seconds,
            min_voiced_seconds=min_voiced_seconds,
            max_seconds=max_seconds,
            threshold_factor=threshold_factor,
            min_threshold=min_threshold,
        )
        self.chunk_frames = max(1, int(round(positive(owner, "chunk_seconds", chunk_seconds) * sample_rate)))
        self.calibration_seconds = positive(owner, "calibration_seconds", calibration_seconds)
        self.threshold: float | None = None
        self._pa: Any = None
        self._stream: Any = None
        self._cancelled = False

    def cancel(self) -> None:
        """End the reading in progress after its current chunk (from any thread): the service is stopping."""
        self._cancelled = True

    def __enter__(self) -> PyAudioTalkSensor:
        self._pa = open_pyaudio()  # first: it says how to install PyAudio when it is missing
        import pyaudio

        try:
            index = find_device(self._pa, self.device, direction="input")
            self._stream = self._pa.open(
                format=pyaudio.paInt16,
                channels=1,
                rate=self.rule.sample_rate,
                input=True,
                input_device_index=index,
                frames_per_buffer=self.chunk_frames,
                start=False,
            )
            self.calibrate()
        except BaseException:
            self._release()
            raise
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self._release()

    def _release(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None
        if self._pa is not None:
            self._pa.terminate()
            self._pa = None

    def _read(self) -> np.ndarray:
        data = self._stream.read(self.chunk_frames, exception_on_overflow=False)
        return np.frombuffer(data, dtype=np.int16)

    def calibrate(self) -> float:
        """Record ambient sound (nobody talking) and set the talk threshold from it."""
        needed = int(round(self.calibration_seconds * self.rule.sample_rate))
        chunks: list[np.ndarray] = []
        self._stream.start_stream()
        try:
            while sum(len(c) for c in chunks) < needed:
                chunks.append(self._read())
        finally:
            self._stream.stop_stream()
        self.threshold = threshold_from_ambient(np.concatenate(chunks)[:needed], self.rule)
        log.info("audio: threshold %.0f from %.1f s of ambient sound", self.threshold, self.calibration_seconds)
        return self.threshold

    def talk_seconds(self, step: int, timeout: float) -> float | None:
        if self._stream is None or self.threshold is None:
            raise RuntimeError("audio: the microphone is not open (use the back-end as a context manager)")
        meter = TalkMeter(self.threshold, self.rule)
        deadline = time.monotonic() + timeout
        self._stream.start_stream()
        try:
            while not meter.feed(self._read()):
                if time.monotonic() >= deadline or self._cancelled:
                    break
        except OSError as exc:
            log.warning("audio: step %d: reading the microphone failed: %s", step, exc)
            return meter.talk_seconds if meter.talk_windows else None
        finally:
            if self._stream.is_active():
                self._stream.stop_stream()
        if not meter.done:
            if meter.talk_windows == 0:
                return None  # not even one whole window heard: no reading
            log.info("audio: step %d: timeout after %.1f s, person still talking", step, meter.seconds_heard)
        return meter.talk_seconds
