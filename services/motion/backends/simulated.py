"""Arms that only log, going through each motion's poses: a motion takes ``seconds_per_motion`` (0: at once)."""

from __future__ import annotations

import logging
import threading
from collections import deque
from typing import ClassVar

import msgspec

from protocol.catalogue import Motion
from services.common.options import BackendOptions, NotNegative
from protocol.choreography import REST_ANGLE, choreography

log = logging.getLogger(__name__)

#: how many of the last motions ``performed`` keeps
REMEMBERED = 1000


class SimulatedArmsOptions(BackendOptions, frozen=True):
    #: seconds a motion takes (0: at once)
    seconds_per_motion: NotNegative = 0.0


class SimulatedArms:
    Options: ClassVar[type[msgspec.Struct]] = SimulatedArmsOptions

    def __init__(self, options: SimulatedArmsOptions) -> None:
        self.seconds_per_motion = options.seconds_per_motion
        self.performed: deque[Motion] = deque(maxlen=REMEMBERED)  # the last ones, for tests: a long run must not grow
        self.position = Motion.REST
        self._angles = (REST_ANGLE, REST_ANGLE)
        self._stop = threading.Event()

    @property
    def instant(self) -> bool:
        """A motion takes no time: the service may perform it on Zenoh's thread."""
        return not self.seconds_per_motion

    def __enter__(self) -> SimulatedArms:
        return self

    def __exit__(self, *exc: object) -> None:
        self.rest()

    def perform(self, motion: Motion) -> None:
        log.debug("arms: %s", motion)
        poses = choreography(motion)
        self._stop.clear()
        self.position = motion
        for pose in poses:
            self._angles = (pose.left, pose.right)
            if self.seconds_per_motion and self._stop.wait(self.seconds_per_motion / len(poses)):
                break
        self.performed.append(motion)

    def stop(self) -> None:
        """Cut a motion short (from another thread)."""
        self._stop.set()

    def rest(self) -> None:
        self.position = Motion.REST
        self._angles = (REST_ANGLE, REST_ANGLE)

    def angles(self) -> tuple[float | None, float | None]:
        return self._angles
