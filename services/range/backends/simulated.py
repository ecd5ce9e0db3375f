"""The simulated participant's distance, heard over the bus (``participant/response``)."""

from __future__ import annotations

from services.common.participant_feed import ParticipantFeed


class SimulatedDistanceSensor:
    """Reports how far the simulated person stood in that step."""

    def __init__(self, participant: ParticipantFeed) -> None:
        self.participant = participant

    def __enter__(self) -> SimulatedDistanceSensor:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def distance_cm(self, step: int, timeout: float) -> float | None:
        response = self.participant.wait(step, timeout)
        return None if response is None else response.distance_cm
