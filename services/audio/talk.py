"""Talk length as the paper measures it, with no audio I/O: pure functions over 16-bit samples.

The person's talk is counted in windows of 3 s. A window counts as talk when a voice detector
finds speech in at least ``min_voiced_seconds`` of it (one cough or a door is shorter than that);
listening stops at the first window without talk, or at ``max_seconds``. The detector is either
Silero VAD (services.audio.vad, the default of the microphone and the WAV file) or the energy rule:
a frame is voiced when its RMS level is over a threshold that comes from the ambient sound recorded
at start-up, ``threshold_factor`` times the loud end (95th percentile) of the ambient frame levels,
never below ``min_threshold``. Either detector gives one verdict per frame of its own length; the
windows count samples, so a frame that straddles two windows counts in each for its part.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from enum import StrEnum
from typing import Annotated, Protocol

import msgspec

import numpy as np

from services.common.options import BackendOptions, NotNegative, OptionError, Positive, at_least, positive


class TalkOptions(BackendOptions, frozen=True):
    """The options the three talk back-ends share (``[audio.options]``: the microphone's, the WAV
    file's and the avatar page's); their own add to these. The windows' bounds against each other
    are ``TalkRule``'s checks."""

    #: "silero" (Silero VAD, services.audio.vad) or "energy" (the level rule)
    detector: str = "silero"
    #: silero: speech from this probability on
    vad_threshold: Annotated[float, msgspec.Meta(gt=0, lt=1)] = 0.5
    #: energy: ambient sound heard first to set the threshold (stay quiet), seconds
    calibration_seconds: Positive = 2.0
    #: energy: threshold = factor x loud end of ambient levels
    threshold_factor: Positive = 4.0
    #: energy: lowest threshold (RMS of 16-bit samples)
    min_threshold: NotNegative = 100.0
    #: the paper's window, seconds
    window_seconds: Positive = 3.0
    #: speech a window needs to count as talk, seconds
    min_voiced_seconds: NotNegative = 0.3
    #: stop listening after this much talk, seconds
    max_seconds: Positive = 60.0


@dataclass(frozen=True)
class TalkRule:
    """How talk is measured. Levels are RMS of 16-bit samples over frames of ``frame_seconds``."""

    sample_rate: int = 16000
    window_seconds: float = 3.0
    frame_seconds: float = 0.02
    min_voiced_seconds: float = 0.3
    max_seconds: float = 60.0
    threshold_factor: float = 4.0
    min_threshold: float = 100.0

    def __post_init__(self) -> None:
        owner = "audio"
        positive(owner, "sample_rate", self.sample_rate)
        positive(owner, "window_seconds", self.window_seconds)
        positive(owner, "frame_seconds", self.frame_seconds)
        at_least(owner, "min_voiced_seconds", self.min_voiced_seconds, 0.0)
        positive(owner, "threshold_factor", self.threshold_factor)
        at_least(owner, "min_threshold", self.min_threshold, 0.0)
        if self.frame_length < 1:
            raise OptionError(f"{owner}: option 'frame_seconds' {self.frame_seconds} is under one sample")
        if self.frame_seconds > self.window_seconds:
            raise OptionError(f"{owner}: option 'frame_seconds' must not exceed 'window_seconds'")
        if self.min_voiced_seconds > self.window_seconds:
            raise OptionError(f"{owner}: option 'min_voiced_seconds' must not exceed 'window_seconds'")
        if not self.max_seconds >= self.window_seconds:
            raise OptionError(
                f"{owner}: option 'max_seconds' must be at least 'window_seconds' "
                f"({self.window_seconds}), not {self.max_seconds!r}"
            )

    @classmethod
    def from_options(cls, sample_rate: int, options: TalkOptions) -> TalkRule:
        """The rule from a back-end's talk options."""
        return cls(
            sample_rate=sample_rate,
            window_seconds=options.window_seconds,
            min_voiced_seconds=options.min_voiced_seconds,
            max_seconds=options.max_seconds,
            threshold_factor=options.threshold_factor,
            min_threshold=options.min_threshold,
        )

    @property
    def frame_length(self) -> int:
        return int(round(self.sample_rate * self.frame_seconds))

    @property
    def window_length(self) -> int:
        return max(1, int(round(self.window_seconds * self.sample_rate)))

    @property
    def max_windows(self) -> int:
        return int(self.max_seconds // self.window_seconds)

    @property
    def min_voiced_samples(self) -> int:
        """Voiced samples a window needs to be talk (at least one)."""
        return max(1, int(np.ceil(self.min_voiced_seconds * self.sample_rate - 1e-9)))


def frame_levels(samples: np.ndarray, frame_length: int) -> np.ndarray:
    """RMS level of each whole frame of ``frame_length`` samples (a partial tail is left out)."""
    count = len(samples) // frame_length
    frames = np.asarray(samples[: count * frame_length], dtype=np.float64).reshape(count, frame_length)
    levels: np.ndarray = np.sqrt(np.mean(frames * frames, axis=1))
    return levels


def threshold_from_ambient(samples: np.ndarray, rule: TalkRule) -> float:
    """The talk threshold from ambient sound recorded with nobody talking (start-up calibration)."""
    levels = frame_levels(samples, rule.frame_length)
    if levels.size == 0:
        raise ValueError(
            f"audio: calibration needs at least {rule.frame_seconds} s of ambient sound, got {len(samples)} samples"
        )
    return max(rule.min_threshold, rule.threshold_factor * float(np.percentile(levels, 95)))


class VoiceDetector(Protocol):
    """Finds speech: one verdict for each whole frame of ``frame_length`` samples it is given.

    It may keep state from call to call (Silero's recurrent state); ``reset`` forgets it."""

    frame_length: int

    def voiced(self, samples: np.ndarray) -> np.ndarray: ...

    def reset(self) -> None: ...

    def describe(self) -> str: ...


class EnergyDetector:
    """The energy rule: a frame is voiced when its RMS level is over ``threshold``."""

    def __init__(self, threshold: float, frame_length: int) -> None:
        self.threshold = float(threshold)
        self.frame_length = frame_length

    def voiced(self, samples: np.ndarray) -> np.ndarray:
        verdicts: np.ndarray = frame_levels(samples, self.frame_length) > self.threshold
        return verdicts

    def reset(self) -> None:
        pass

    def describe(self) -> str:
        return f"energy rule, threshold {self.threshold:.0f}"


class TalkEnd(StrEnum):
    SILENCE = "silence"  # a window without talk: the person stopped (or never started)
    MAXIMUM = "maximum"  # talked through max_seconds


class TalkMeter:
    """Counts talk windows in audio fed in chunks of any size, until the person stops or the maximum.

    ``feed`` returns True once the measurement is over; ``talk_seconds`` is then the result.
    """

    def __init__(self, detector: VoiceDetector, rule: TalkRule) -> None:
        self.detector = detector
        self.rule = rule
        self.talk_windows = 0
        self.end: TalkEnd | None = None
        self.samples_heard = 0
        self._pending = np.empty(0, dtype=np.int16)
        self._samples_in_window = 0
        self._voiced_in_window = 0
        detector.reset()

    @property
    def done(self) -> bool:
        return self.end is not None

    @property
    def talk_seconds(self) -> float:
        return self.talk_windows * self.rule.window_seconds

    @property
    def seconds_heard(self) -> float:
        return self.samples_heard / self.rule.sample_rate

    def feed(self, samples: np.ndarray) -> bool:
        if self.done:
            return True
        self.samples_heard += len(samples)
        if self._pending.size:
            samples = np.concatenate((self._pending, samples))
        length = self.detector.frame_length
        usable = len(samples) - len(samples) % length
        self._pending = samples[usable:].copy()
        if not usable:  # not one whole frame yet
            return False
        voiced = np.repeat(self.detector.voiced(samples[:usable]), length)  # each frame's verdict, per sample
        per_window = self.rule.window_length
        start = 0
        while start < len(voiced) and not self.done:
            take = min(per_window - self._samples_in_window, len(voiced) - start)
            self._voiced_in_window += int(np.count_nonzero(voiced[start : start + take]))
            self._samples_in_window += take
            start += take
            if self._samples_in_window == per_window:
                self._close_window()
        return self.done

    def _close_window(self) -> None:
        talked = self._voiced_in_window >= self.rule.min_voiced_samples
        self._samples_in_window = 0
        self._voiced_in_window = 0
        if not talked:
            self.end = TalkEnd.SILENCE
            return
        self.talk_windows += 1
        if self.talk_windows >= self.rule.max_windows:
            self.end = TalkEnd.MAXIMUM


def measure_talk(samples: np.ndarray, detector: VoiceDetector, rule: TalkRule) -> float:
    """Talk seconds in a whole recording (audio after its end counts as silence)."""
    meter = TalkMeter(detector, rule)
    if not meter.feed(np.asarray(samples, dtype=np.int16)):
        meter.feed(np.zeros(2 * rule.window_length + detector.frame_length, dtype=np.int16))
    return meter.talk_seconds


def talk_from_labels(turns: Iterable[tuple[float, float]], start: float, rule: TalkRule) -> float:
    """The talk seconds ``rule`` gives labelled speech ``turns`` ((start, end) in s) listening from
    ``start``: what a detector that heard exactly the labels would give (overlapping turns count once)."""
    spans = sorted(turns)
    windows = 0
    while windows < rule.max_windows:
        low = start + windows * rule.window_seconds
        high = low + rule.window_seconds
        voiced, reached = 0.0, low
        for begin, end in spans:
            begin, end = max(begin, reached), min(end, high)
            if end > begin:
                voiced += end - begin
                reached = end
        if voiced < rule.min_voiced_seconds - 1e-9:
            break
        windows += 1
    return windows * rule.window_seconds


#: the voice detectors a back-end can use (option ``detector``); the first is the default
DETECTORS = ("silero", "energy")


def detector_choice(owner: str, detector: str) -> str:
    if detector not in DETECTORS:
        raise OptionError(f"{owner}: option 'detector' must be one of {', '.join(DETECTORS)}, not {detector!r}")
    return detector


def open_detector(name: str, rule: TalkRule, vad_threshold: float, ambient: Callable[[], np.ndarray]) -> VoiceDetector:
    """The detector ``name``: Silero VAD (its model checked and loaded), or the energy rule calibrated on
    ``ambient()`` (called only for it: Silero needs no calibration)."""
    if name == "energy":
        return EnergyDetector(threshold_from_ambient(ambient(), rule), rule.frame_length)
    from services.audio.vad import SileroDetector  # onnxruntime only when it is used

    return SileroDetector(vad_threshold)
