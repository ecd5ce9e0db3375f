"""motion's pure core: perform the action's arm motion, then rest; report done."""

from __future__ import annotations

from protocol.catalogue import Motion
from protocol.messages import ActionCommand
from services.common.actuator_service import ActuatorCore
from services.common.sensors import Arms


class MotionCore(ActuatorCore):
    service = "motion"
    backend: Arms

    def perform(self, command: ActionCommand) -> None:
        if command.action.motion is not Motion.REST:
            self.backend.perform(command.action.motion)
        self.backend.rest()
