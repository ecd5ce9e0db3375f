"""The simulated participant's distance, heard over the bus (``participant/response``)."""

from __future__ import annotations

from services.common.participant_feed import SimulatedSensor


class SimulatedDistanceSensor(SimulatedSensor):
    """Reports how far the simulated person stood in that step."""

    def distance_cm(self, step: int, timeout: float) -> float | None:
        response = self.response(step, timeout)
        return None if response is None else response.distance_cm
