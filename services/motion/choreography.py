"""The arms' limits and options; what each motion is, its poses, is the catalogue's
(``protocol/choreography.py``), shared with the web service, which checks the avatar's cues against it."""

from __future__ import annotations

from protocol.choreography import Pose
from services.common.options import BackendOptions, NotNegative


class ArmOptions(BackendOptions, frozen=True):
    """The options of the arms, servos or the avatar page's (``[motion.options]``); a pose outside
    ``lowest_angle``..``highest_angle`` is refused before anything moves."""

    #: the motions' tempo, seconds a beat
    beat_seconds: NotNegative = 0.4
    #: arm limit, degrees raised from hanging down
    lowest_angle: NotNegative = 0.0
    #: arm limit (the toy's shoulder seam); at least lowest_angle
    highest_angle: NotNegative = 165.0


class AngleRefused(ValueError):
    """A pose outside the arms' configured limits; it was not sent to the arms."""


def check_pose(pose: Pose, lowest: float, highest: float) -> None:
    """Refuse a pose with an arm outside ``lowest..highest`` degrees (servos and avatar alike)."""
    for arm, angle in (("left", pose.left), ("right", pose.right)):
        if not lowest <= angle <= highest:
            raise AngleRefused(f"motion: {arm} arm to {angle} degrees refused: limits are {lowest}..{highest}")
