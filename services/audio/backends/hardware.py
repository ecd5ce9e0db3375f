"""The robot's microphone through PyAudio (a USB microphone on the Raspberry Pi)."""

from __future__ import annotations

import logging
import time
from types import TracebackType
from typing import Annotated, Any, ClassVar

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
from services.common.audio_devices import find_device, open_pyaudio
from services.common.options import OptionError, Positive, device_choice

log = logging.getLogger(__name__)


class MicrophoneOptions(TalkOptions, frozen=True):
    """The microphone's options: the talk options and where its sound comes from."""

    #: PortAudio device index or (part of) its name; None: the system default
    device: int | str | None = None
    #: Hz (Silero VAD takes 16000 only)
    sample_rate: Annotated[int, msgspec.Meta(ge=8000)] = 16000
    #: one read from the device, seconds
    chunk_seconds: Positive = 0.1


class PyAudioTalkSensor:
    """Talk length from a microphone, in 3 s windows, with Silero VAD or the energy rule.

    Options (``[audio.options]``): ``MicrophoneOptions``, each documented there.

    The stream runs only while listening, so a step never hears sound from before it. When the
    timeout comes first, the talk counted so far is returned (the person was still talking);
    ``None`` when not even one whole window was heard by then.
    """

    Options: ClassVar[type[msgspec.Struct]] = MicrophoneOptions

    def __init__(self, options: MicrophoneOptions) -> None:
        owner = "audio (pyaudio)"
        self.device = device_choice(owner, "device", options.device)
        sample_rate = options.sample_rate
        self.detector_name = detector_choice(owner, options.detector)
        if self.detector_name == "silero" and sample_rate != VAD_RATE:
            raise OptionError(
                f"{owner}: option 'sample_rate' must be {VAD_RATE} for Silero VAD, not {sample_rate!r}"
                ' (or choose detector = "energy")'
            )
        self.vad_threshold = options.vad_threshold
        self.rule = TalkRule.from_options(sample_rate, options)
        self.chunk_frames = max(1, int(round(options.chunk_seconds * sample_rate)))
        self.calibration_seconds = options.calibration_seconds
        self.threshold: float | None = None  # the energy rule's, once calibrated
        self.detector: VoiceDetector | None = None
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
            self.detector = open_detector(self.detector_name, self.rule, self.vad_threshold, self.record_ambient)
            if isinstance(self.detector, EnergyDetector):
                self.threshold = self.detector.threshold
                log.info("audio: threshold %.0f from %.1f s of ambient sound", self.threshold, self.calibration_seconds)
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

    def describe(self) -> str:
        where = "the default input" if self.device is None else f"input {self.device!r}"
        found = "not open" if self.detector is None else self.detector.describe()
        return f"microphone ({where}, PyAudio, {self.rule.sample_rate} Hz); talk by {found}"

    def record_ambient(self) -> np.ndarray:
        """Ambient sound (nobody talking) for the energy rule's threshold: ``calibration_seconds`` of it."""
        needed = int(round(self.calibration_seconds * self.rule.sample_rate))
        chunks: list[np.ndarray] = []
        self._stream.start_stream()
        try:
            while sum(len(c) for c in chunks) < needed:
                chunks.append(self._read())
        finally:
            self._stream.stop_stream()
        return np.concatenate(chunks)[:needed]

    def talk_seconds(self, step: int, timeout: float) -> float | None:
        if self._stream is None or self.detector is None:
            raise RuntimeError("audio: the microphone is not open (use the back-end as a context manager)")
        meter = TalkMeter(self.detector, self.rule)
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
