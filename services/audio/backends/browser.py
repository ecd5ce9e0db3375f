"""Talk length from the avatar page's microphone: its RMS levels (one every ~0.1 s) on the bus.

The rules are the microphone's (services.audio.talk): 3 s windows, a window is talk when the level
is over the threshold for ``min_voiced_seconds`` of it, and the threshold comes from the ambient
sound of the first ``calibration_seconds`` after the page connects (again after each reconnect).
Each level stands for ``level_seconds`` of sound; it is fed to the same ``TalkMeter`` as a frame
of that length whose RMS is the level, so not one rule is written twice.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from protocol.bus import BusSettings
from services.audio.talk import EnergyDetector, TalkMeter, TalkRule, threshold_from_ambient
from services.common.options import positive
from services.web.feed import PageBackend

log = logging.getLogger(__name__)

#: samples that stand for one level (its frame); any number gives the same RMS
SAMPLES_PER_LEVEL = 10
#: a pause in the level stream this long means the page went away; the next levels recalibrate
RECONNECT_GAP = 1.0
FULL_SCALE = 32767  # the page's levels are 0..1; the talk rules' thresholds are in 16-bit units


def level_samples(rms: float) -> np.ndarray:
    return np.full(SAMPLES_PER_LEVEL, min(FULL_SCALE, round(rms * FULL_SCALE)), dtype=np.int16)


class BrowserTalkSensor(PageBackend):
    """Options (``[audio.options]``): calibration_seconds 2.0, threshold_factor, min_threshold,
    window_seconds, min_voiced_seconds, max_seconds (as for the microphone), level_seconds 0.1."""

    def __init__(
        self,
        bus: BusSettings | None = None,
        robot: str = "manami",
        calibration_seconds: float = 2.0,
        threshold_factor: float = 4.0,
        min_threshold: float = 100.0,
        window_seconds: float = 3.0,
        min_voiced_seconds: float = 0.3,
        max_seconds: float = 60.0,
        level_seconds: float = 0.1,
    ) -> None:
        owner = "audio (browser)"
        self.level_seconds = positive(owner, "level_seconds", level_seconds)
        self.rule = TalkRule.from_options(
            max(1, round(SAMPLES_PER_LEVEL / self.level_seconds)),
            frame_seconds=self.level_seconds,
            window_seconds=window_seconds,
            min_voiced_seconds=min_voiced_seconds,
            max_seconds=max_seconds,
            threshold_factor=threshold_factor,
            min_threshold=min_threshold,
        )
        self.calibration_levels = max(
            1, round(positive(owner, "calibration_seconds", calibration_seconds) / self.level_seconds)
        )
        super().__init__(bus, robot, ("level",))
        self.threshold: float | None = None
        self._calibrated_from: float | None = None  # when the stream the threshold belongs to began

    def describe(self) -> str:
        # the page sends loudness levels only, so no detector better than the level rule can run on them
        return (
            f"the avatar page's microphone levels (one every {self.level_seconds:g} s); talk by the energy rule,"
            f" its threshold from the first {self.calibration_levels} levels of each stream"
        )

    def _stream_start(self) -> float | None:
        """When the page's current level stream began (the first level after a gap)."""
        heard = [at for at, _ in self.feed.heard_levels()]
        if not heard:
            return None
        start = heard[0]
        for before, after in zip(heard, heard[1:]):
            if after - before > RECONNECT_GAP:
                start = after
        return start

    def _calibrate(self, deadline: float) -> float | None:
        """The threshold for the current stream, waiting for its ambient levels until ``deadline``."""

        def ready() -> bool:
            start = self._stream_start()
            if start is None:
                return False
            return (
                start == self._calibrated_from or len(self.feed.heard_levels(start - 1e-9)) >= self.calibration_levels
            )

        if not self.feed.wait(ready, deadline):
            return None
        start = self._stream_start()
        if start is None:  # the page went between ``ready`` and here
            return None
        if start != self._calibrated_from:
            ambient = [level for _, level in self.feed.heard_levels(start - 1e-9)[: self.calibration_levels]]
            samples = np.concatenate([level_samples(level.rms) for level in ambient])
            self.threshold = threshold_from_ambient(samples, self.rule)
            self._calibrated_from = start
            log.info(
                "audio (browser): calibrated on %d levels from the page: threshold %.0f", len(ambient), self.threshold
            )
        return self.threshold

    def talk_seconds(self, step: int, timeout: float) -> float | None:
        asked = time.monotonic()
        deadline = asked + timeout
        threshold = self._calibrate(deadline)
        if threshold is None:
            log.warning("audio (browser): step %d: no levels from an avatar page to calibrate on", step)
            return None
        meter = TalkMeter(EnergyDetector(threshold, self.rule.frame_length), self.rule)
        cursor = asked
        while True:
            fresh = self.feed.wait(lambda since=cursor: self.feed.heard_levels(since), deadline)
            for heard_at, level in fresh or ():
                cursor = heard_at
                if meter.feed(level_samples(level.rms)):
                    return meter.talk_seconds
            if not fresh and time.monotonic() >= deadline:
                # the page went quiet (closed, frozen): the talk so far, or no reading
                return meter.talk_seconds if meter.talk_windows else None
