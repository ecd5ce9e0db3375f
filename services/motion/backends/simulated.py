"""Arms that only log: each motion takes ``seconds_per_motion`` (0: at once)."""

from __future__ import annotations

import logging
import time

from protocol.catalogue import Motion

log = logging.getLogger(__name__)


class SimulatedArms:
    def __init__(self, seconds_per_motion: float = 0.0) -> None:
        if seconds_per_motion < 0:
            raise ValueError(f"seconds_per_motion must be 0 or more, not {seconds_per_motion}")
        self.seconds_per_motion = seconds_per_motion
        self.performed: list[Motion] = []
        self.position = Motion.REST

    def __enter__(self) -> SimulatedArms:
        return self

    def __exit__(self, *exc: object) -> None:
        self.rest()

    def perform(self, motion: Motion) -> None:
        log.debug("arms: %s", motion)
        if self.seconds_per_motion:
            time.sleep(self.seconds_per_motion)
        self.performed.append(motion)
        self.position = motion

    def rest(self) -> None:
        self.position = Motion.REST
