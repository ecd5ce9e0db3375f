"""The two SG-90 shoulder servos through gpiozero's ``AngularServo``."""

from __future__ import annotations

import logging
import threading
import time
from types import TracebackType
from typing import Any, ClassVar

import msgspec

from protocol.catalogue import Motion
from services.common.options import OptionError, Pin, Positive, at_least
from protocol.choreography import REST_ANGLE, Pose, choreography
from services.motion.choreography import AngleRefused, ArmOptions, check_pose

log = logging.getLogger(__name__)

SERVO_TRAVEL = 180.0  # degrees an SG-90 turns between its shortest and longest pulse


__all__ = ["AngleRefused", "ServoArms"]


class ServoOptions(ArmOptions, frozen=True):
    """The servos' options (``[motion.options]``): the arms' and the servos' own."""

    #: GPIO (BCM) pins of the servos' signal wires (hardware PWM)
    left_pin: Pin = 12
    right_pin: Pin = 13
    #: pulse at 0 degrees of servo travel (SG-90)
    min_pulse_ms: Positive = 0.5
    #: pulse at 180 degrees (SG-90)
    max_pulse_ms: Positive = 2.4
    #: PWM period
    frame_ms: Positive = 20.0
    #: the left servo is mounted mirrored (angle 0 is its longest pulse)
    left_reversed: bool = True
    right_reversed: bool = False


class ServoArms:
    """Both arms, driven pose by pose; every angle is checked against the limits before any move.

    Options (``[motion.options]``): ``ServoOptions``, each documented there.

    ``pin_factory`` (not an option): a gpiozero pin factory object (tests); default: gpiozero's choice.
    A refused pose raises ``AngleRefused``; the arms stay where they were. On exit the arms go
    to rest and the pulses stop, so the servos do not buzz.
    """

    Options: ClassVar[type[msgspec.Struct]] = ServoOptions

    def __init__(self, options: ServoOptions, *, pin_factory: Any = None) -> None:
        owner = "motion (servo)"
        left_pin, right_pin = options.left_pin, options.right_pin
        if left_pin == right_pin:
            raise OptionError(f"{owner}: options 'left_pin' and 'right_pin' are both {left_pin!r}")
        self.left_pin, self.right_pin = left_pin, right_pin
        self.lowest = options.lowest_angle
        self.highest = at_least(owner, "highest_angle", options.highest_angle, self.lowest)
        if self.highest > SERVO_TRAVEL:
            raise OptionError(
                f"{owner}: option 'highest_angle' {options.highest_angle} is beyond the servo's {SERVO_TRAVEL:.0f}"
            )
        if not self.lowest <= REST_ANGLE <= self.highest:
            raise OptionError(f"{owner}: the rest angle {REST_ANGLE} must lie within 'lowest_angle'..'highest_angle'")
        self.min_pulse = options.min_pulse_ms / 1000.0
        self.max_pulse = options.max_pulse_ms / 1000.0
        self.frame = options.frame_ms / 1000.0
        if not self.min_pulse < self.max_pulse < self.frame:
            raise OptionError(f"{owner}: options need min_pulse_ms < max_pulse_ms < frame_ms")
        self.left_reversed, self.right_reversed = options.left_reversed, options.right_reversed
        self.beat_seconds = options.beat_seconds
        self.pin_factory = pin_factory
        self._servos: tuple[Any, Any] | None = None
        self._stop = threading.Event()

    def _servo(self, pin: int | str, reversed_: bool) -> Any:
        from gpiozero import AngularServo

        low, high = (SERVO_TRAVEL, 0.0) if reversed_ else (0.0, SERVO_TRAVEL)
        return AngularServo(
            pin,
            initial_angle=REST_ANGLE,
            min_angle=low,
            max_angle=high,
            min_pulse_width=self.min_pulse,
            max_pulse_width=self.max_pulse,
            frame_width=self.frame,
            pin_factory=self.pin_factory,
        )

    def __enter__(self) -> ServoArms:
        left = self._servo(self.left_pin, self.left_reversed)
        try:
            right = self._servo(self.right_pin, self.right_reversed)
        except BaseException:
            left.close()
            raise
        self._servos = (left, right)
        self._stop.clear()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        if self._servos is None:
            return
        try:
            self.rest()
            time.sleep(self.beat_seconds)  # let the arms get there before the pulses stop
        finally:
            for servo in self._servos:
                servo.close()
            self._servos = None

    def check(self, pose: Pose) -> None:
        check_pose(pose, self.lowest, self.highest)

    def pose(self, left: float, right: float) -> None:
        """Move both arms at once (no wait); refused, and nothing moves, if outside the limits."""
        self._move(Pose(left, right, beats=0))

    def _move(self, pose: Pose) -> None:
        if self._servos is None:
            raise RuntimeError("motion: the servos are not open (use the back-end as a context manager)")
        self.check(pose)
        left, right = self._servos
        left.angle, right.angle = pose.left, pose.right

    def perform(self, motion: Motion) -> None:
        poses = choreography(motion)
        for pose in poses:  # the whole motion is checked before the first move
            self.check(pose)
        self._stop.clear()
        for pose in poses:
            self._move(pose)
            if self._stop.wait(pose.beats * self.beat_seconds):
                break

    def stop(self) -> None:
        """Cut a motion short (from another thread); the caller then calls ``rest``."""
        self._stop.set()

    def rest(self) -> None:
        self._move(Pose(REST_ANGLE, REST_ANGLE))

    def angles(self) -> tuple[float | None, float | None]:
        """Where the arms are, read back from the pins' pulse widths (``None``: not driven)."""
        if self._servos is None:
            return None, None
        left, right = (servo.angle for servo in self._servos)
        # + 0.0: a mirrored servo at 0 reads back -0.0
        return (None if left is None else round(left, 1) + 0.0), (None if right is None else round(right, 1) + 0.0)
