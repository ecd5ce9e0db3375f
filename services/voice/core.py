"""voice's pure core: say the words of the robot's own catalogue entry for the action; report done."""

from __future__ import annotations

from protocol.catalogue import Action
from services.common.actuator_service import ActuatorCore
from services.common.sensors import Speaker


class VoiceCore(ActuatorCore):
    service = "voice"
    backend: Speaker

    def perform(self, action: Action) -> None:
        self.backend.say(action)
