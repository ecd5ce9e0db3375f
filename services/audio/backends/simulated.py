"""The simulated participant's talk, heard over the bus (``participant/response``)."""

from __future__ import annotations

from services.common.participant_feed import SimulatedSensor


class SimulatedTalkSensor(SimulatedSensor):
    """Reports the talk length the simulated person answered with in that step."""

    def talk_seconds(self, step: int, timeout: float) -> float | None:
        response = self.response(step, timeout)
        return None if response is None else response.talk_seconds
