"""What each arm motion is: a sequence of poses of the two shoulder servos, as data.

Angles are degrees an arm is raised from hanging down: 0 at the side, 90 straight forward, 180
straight up. Durations are in beats, so one option (``beat_seconds``) sets the tempo. The robot has
no head servo, so ``nod`` is a small bob of both arms.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.catalogue import Motion
from services.common.options import BackendOptions, NotNegative

REST_ANGLE = 0.0


class ArmOptions(BackendOptions, frozen=True):
    """The options of the arms, servos or the avatar page's (``[motion.options]``); a pose outside
    ``lowest_angle``..``highest_angle`` is refused before anything moves."""

    #: the motions' tempo, seconds a beat
    beat_seconds: NotNegative = 0.4
    #: arm limit, degrees raised from hanging down
    lowest_angle: NotNegative = 0.0
    #: arm limit (the toy's shoulder seam); at least lowest_angle
    highest_angle: NotNegative = 165.0


@dataclass(frozen=True)
class Pose:
    left: float
    right: float
    beats: float = 1.0


def _waves(up: float, down: float, times: int, *, left: bool, right: bool) -> tuple[Pose, ...]:
    poses = []
    for _ in range(times):
        for angle in (up, down):
            poses.append(Pose(angle if left else REST_ANGLE, angle if right else REST_ANGLE))
    return tuple(poses)


def _alternate(high: float, low: float, times: int) -> tuple[Pose, ...]:
    return tuple(pose for _ in range(times) for pose in (Pose(high, low), Pose(low, high)))


REST = (Pose(REST_ANGLE, REST_ANGLE),)

CHOREOGRAPHY: dict[Motion, tuple[Pose, ...]] = {
    Motion.REST: REST,
    # the three dances: raise, wave between 150 and 110 three times, then down
    Motion.WAVE_RIGHT: (Pose(0, 150), *_waves(150, 110, 3, left=False, right=True), Pose(0, 150)) + REST,
    Motion.WAVE_LEFT: (Pose(150, 0), *_waves(150, 110, 3, left=True, right=False), Pose(150, 0)) + REST,
    Motion.WAVE_BOTH: (Pose(150, 150), *_alternate(150, 110, 3), Pose(150, 150)) + REST,
    # gestures
    Motion.RAISE_RIGHT: (Pose(0, 160, beats=3),) + REST,
    Motion.RAISE_LEFT: (Pose(160, 0, beats=3),) + REST,
    Motion.RAISE_BOTH: (Pose(160, 160, beats=3),) + REST,
    Motion.FLAP: _waves(70, 20, 4, left=True, right=True) + REST,
    Motion.NOD: _waves(35, 10, 2, left=True, right=True) + REST,
}


class AngleRefused(ValueError):
    """A pose outside the arms' configured limits; it was not sent to the arms."""


def check_pose(pose: Pose, lowest: float, highest: float) -> None:
    """Refuse a pose with an arm outside ``lowest..highest`` degrees (servos and avatar alike)."""
    for arm, angle in (("left", pose.left), ("right", pose.right)):
        if not lowest <= angle <= highest:
            raise AngleRefused(f"motion: {arm} arm to {angle} degrees refused: limits are {lowest}..{highest}")


def choreography(motion: Motion | str) -> tuple[Pose, ...]:
    try:
        return CHOREOGRAPHY[Motion(motion)]
    except ValueError:
        raise ValueError(f"motion: unknown motion {motion!r}; known: {[m.value for m in Motion]}") from None
