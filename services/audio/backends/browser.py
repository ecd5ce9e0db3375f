"""Talk length from the avatar page's microphone: its sound (16 kHz mono PCM, ``MicAudio``) on the bus.

The page sends its microphone as it comes, in chunks of 0.1 s from an AudioWorklet (the web service
lets through at most 16000 samples a second and a little more, and drops and counts the rest).
The rules are the microphone's (services.audio.talk), with the same detectors: Silero VAD by
default, or the energy rule, whose threshold comes from the first ``calibration_seconds`` of each
of the page's sound streams (a page that opens its microphone again starts a new one). A step
hears the sound that comes after its request, until the person stops, the maximum, or its timeout.
"""

from __future__ import annotations

import logging
import time
from types import TracebackType
from typing import ClassVar

import msgspec

from protocol.bus import BusSettings
from protocol.messages import MIC_RATE
from services.audio.talk import (
    EnergyDetector,
    TalkMeter,
    TalkOptions,
    TalkRule,
    VoiceDetector,
    detector_choice,
    threshold_from_ambient,
)
from services.common.page_feed import PageBackend

log = logging.getLogger(__name__)


class BrowserTalkSensor(PageBackend):
    """Options (``[audio.options]``, ``TalkOptions``): detector ("silero" or "energy"), vad_threshold 0.5,
    calibration_seconds 2.0 (the energy rule's ambient sound), threshold_factor, min_threshold,
    window_seconds, min_voiced_seconds, max_seconds (as for the microphone)."""

    Options: ClassVar[type[msgspec.Struct]] = TalkOptions
    provided: ClassVar[tuple[str, ...]] = ("bus", "robot")

    def __init__(self, options: TalkOptions, bus: BusSettings | None = None, robot: str = "manami") -> None:
        owner = "audio (browser)"
        self.detector_name = detector_choice(owner, options.detector)
        self.vad_threshold = options.vad_threshold
        self.rule = TalkRule.from_options(MIC_RATE, options)
        self.calibration_length = round(options.calibration_seconds * MIC_RATE)
        opening = self.calibration_length if self.detector_name == "energy" else 0
        super().__init__(bus, robot, ("audio",), opening_samples=opening)
        self.detector: VoiceDetector | None = None  # Silero's, once open; the energy rule's, once calibrated
        self.threshold: float | None = None
        self._calibrated_stream = 0

    def __enter__(self) -> BrowserTalkSensor:
        if self.detector_name == "silero":  # its model is checked and loaded before the service says it is up
            from services.audio.vad import SileroDetector  # onnxruntime only when it is used

            self.detector = SileroDetector(self.vad_threshold)
        super().__enter__()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        super().__exit__(kind, error, trace)
        self.detector = None

    def describe(self) -> str:
        if self.detector_name == "energy":
            found = (
                f"the energy rule, its threshold from the first {self.calibration_length / MIC_RATE:g} s"
                " of each of the page's sound streams"
            )
        else:
            found = "not open" if self.detector is None else self.detector.describe()
        return f"the avatar page's microphone ({MIC_RATE} Hz PCM from its AudioWorklet); talk by {found}"

    def _energy_detector(self, deadline: float) -> VoiceDetector | None:
        """The energy rule calibrated on the current stream's opening, waiting for it until ``deadline``."""
        opening = self.feed.wait(self.feed.stream_opening, deadline)
        if opening is None:
            return None
        stream, ambient = opening
        if stream != self._calibrated_stream:
            self.threshold = threshold_from_ambient(ambient, self.rule)
            self.detector = EnergyDetector(self.threshold, self.rule.frame_length)
            self._calibrated_stream = stream
            log.info(
                "audio (browser): calibrated on the first %.1f s of the page's sound: threshold %.0f",
                len(ambient) / MIC_RATE,
                self.threshold,
            )
        return self.detector

    def talk_seconds(self, step: int, timeout: float) -> float | None:
        # from the first chunk to come after the request
        return self.listen(step, time.monotonic() + timeout, self.feed.sound_heard)

    def listen(self, step: int, deadline: float, cursor: int) -> float | None:
        """The talk in the page's sound from its ``cursor``-th chunk heard on, until ``deadline`` (monotonic)."""
        detector = self._energy_detector(deadline) if self.detector_name == "energy" else self.detector
        if detector is None:
            log.warning("audio (browser): step %d: no sound from an avatar page to calibrate on", step)
            return None
        meter = TalkMeter(detector, self.rule)
        began: float | None = None
        while True:
            fresh = self.feed.wait(lambda since=cursor: self.feed.sound_from(since), deadline)
            for heard in fresh or ():
                cursor = heard.number + 1
                if began is None:
                    began = heard.chunk.start / MIC_RATE
                if meter.feed(heard.samples):
                    break
            if meter.done or time.monotonic() >= deadline:
                break
        if began is None:
            log.warning("audio (browser): step %d: no sound from an avatar page", step)
            return None
        # where in the page's stream the step listened: what a step heard can be found in a recording of it
        log.info(
            "audio (browser): step %d: heard the page's sound from %.2f s of its stream for %.1f s: %g s of talk",
            step,
            began,
            meter.seconds_heard,
            meter.talk_seconds,
        )
        if meter.done:
            return meter.talk_seconds
        # the timeout first (the page went quiet, or the person still talks): the talk so far, or no reading
        return meter.talk_seconds if meter.talk_windows else None
