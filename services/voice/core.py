"""voice's pure core: say the action's words; report done."""

from __future__ import annotations

from protocol.messages import ActionCommand
from services.common.actuator_service import ActuatorCore
from services.common.sensors import Speaker


class VoiceCore(ActuatorCore):
    service = "voice"
    backend: Speaker

    def perform(self, command: ActionCommand) -> None:
        self.backend.say(command.action)
