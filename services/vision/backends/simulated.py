"""The simulated participant's facial emotion, heard over the bus (``participant/response``)."""

from __future__ import annotations

from protocol.messages import Emotion
from services.common.participant_feed import SimulatedSensor


class SimulatedEmotionSensor(SimulatedSensor):
    """Reports the emotion the simulated person showed in that step."""

    def emotion(self, step: int, timeout: float) -> Emotion | None:
        response = self.response(step, timeout)
        return None if response is None else response.emotion
