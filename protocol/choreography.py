"""What each arm motion of the catalogue is: a sequence of poses of the two shoulder servos, as data.

Angles are degrees an arm is raised from hanging down: 0 at the side, 90 straight forward, 180
straight up. Durations are in beats, so one option (``beat_seconds``) sets the tempo. The robot has
no head servo, so ``nod`` is a small bob of both arms.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.catalogue import Motion

REST_ANGLE = 0.0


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


def choreography(motion: Motion | str) -> tuple[Pose, ...]:
    try:
        return CHOREOGRAPHY[Motion(motion)]
    except ValueError:
        raise ValueError(f"motion: unknown motion {motion!r}; known: {[m.value for m in Motion]}") from None
