"""motion's pure core: perform the arm motion of the robot's own catalogue entry for the action, then
rest; report done and the arms' pose."""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

from protocol import keys
from protocol.catalogue import Action, Motion
from protocol.messages import ArmsPose, ControlCommand
from services.common.actuator_service import ActuatorCore
from services.common.sensors import Arms
from protocol.choreography import REST_ANGLE

#: degrees from the rest angle within which an arm counts as at rest (servo read-back rounding)
REST_TOLERANCE = 0.5


class MotionCore(ActuatorCore):
    service = "motion"
    report_key: ClassVar[Callable[[str], str] | None] = staticmethod(keys.pose)
    backend: Arms

    def perform(self, action: Action) -> None:
        try:
            if action.motion is not Motion.REST:
                self.backend.perform(action.motion)
        finally:  # a motion that failed or was cut short still ends at rest
            self.backend.rest()

    def on_control(self, command: ControlCommand) -> str | None:
        # stop rests at once too: the learner lets the step under way complete, the arms need not
        if command.command in ("rest", "stop"):
            return f"operator {command.command}"
        return None

    def make_safe(self, reason: str) -> None:
        self.backend.rest()

    def report(self, reason: str) -> ArmsPose:
        left, right = self.backend.angles()
        at_rest = all(a is not None and abs(a - REST_ANGLE) <= REST_TOLERANCE for a in (left, right))
        return ArmsPose(robot=self.robot, step=self.last_step, left=left, right=right, at_rest=at_rest, reason=reason)
