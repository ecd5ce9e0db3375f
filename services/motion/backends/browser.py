"""The avatar's arms on the browser page: each motion's poses (the servos' own choreography, checked
against the same angle limits) are sent to the page as a cue; done when the page says so."""

from __future__ import annotations

import itertools
import threading
import time
from types import TracebackType
from typing import ClassVar

import msgspec

from protocol.bus import BusSettings
from protocol.catalogue import Motion
from protocol.messages import AvatarCue
from services.common.options import at_least
from protocol.choreography import REST_ANGLE, Pose, choreography
from services.motion.choreography import ArmOptions, check_pose
from services.common.page_feed import PageBackend

#: seconds past a motion's own length that the page gets to report it done
DONE_SLACK = 3.0


class PageNotDone(RuntimeError):
    """The avatar page did not report a cue done in time (closed, frozen, or never opened)."""


class BrowserArms(PageBackend):
    """Options (``[motion.options]``, ``ArmOptions``): beat_seconds 0.4, lowest_angle 0, highest_angle 165 (as the servos')."""

    Options: ClassVar[type[msgspec.Struct]] = ArmOptions
    provided: ClassVar[tuple[str, ...]] = ("bus", "robot")

    def __init__(self, options: ArmOptions, bus: BusSettings | None = None, robot: str = "manami") -> None:
        owner = "motion (browser)"
        self.beat_seconds = options.beat_seconds
        self.lowest = options.lowest_angle
        self.highest = at_least(owner, "highest_angle", options.highest_angle, self.lowest)
        self.robot = robot
        super().__init__(bus, robot, ("done",), cue_service="motion")
        self._cues = itertools.count(int(time.time() * 1000) % 10**9)  # a restart does not reuse numbers
        self._stop = threading.Event()
        self._angles: tuple[float, float] = (REST_ANGLE, REST_ANGLE)

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.rest()
        super().__exit__(kind, error, trace)

    def _send(self, poses: tuple[Pose, ...]) -> int:
        cue = next(self._cues)
        self.feed.send_cue(
            AvatarCue(
                robot=self.robot,
                cue=cue,
                part="motion",
                poses=tuple((p.left, p.right, p.beats) for p in poses),
                beat_seconds=self.beat_seconds,
            )
        )
        return cue

    def perform(self, motion: Motion) -> None:
        poses = choreography(motion)
        for pose in poses:  # the whole motion is checked before the page sees any of it
            check_pose(pose, self.lowest, self.highest)
        self._stop.clear()
        cue = self._send(poses)
        self._angles = (poses[0].left, poses[0].right)
        length = sum(p.beats for p in poses) * self.beat_seconds
        deadline = time.monotonic() + length + DONE_SLACK
        done = self.feed.done_for(cue, deadline, self._stop)
        if self._stop.is_set():
            return  # cut short: the caller rests the arms
        if not done:
            raise PageNotDone(
                f"motion: the avatar page did not report {motion} done within {length + DONE_SLACK:.1f} s"
            )
        if not done.ok:
            raise PageNotDone(f"motion: the avatar page failed {motion}: {done.error}")
        self._angles = (poses[-1].left, poses[-1].right)

    def stop(self) -> None:
        self._stop.set()
        self.feed.interrupt()

    def rest(self) -> None:
        self._send((Pose(REST_ANGLE, REST_ANGLE, beats=0),))
        self._angles = (REST_ANGLE, REST_ANGLE)

    def angles(self) -> tuple[float | None, float | None]:
        """Where the avatar's arms were last sent (the page reports no angles back)."""
        return self._angles
