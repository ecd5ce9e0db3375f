"""The simulated participant's distance, heard over the bus (``participant/response``)."""

from __future__ import annotations

from services.common.participant_feed import ParticipantFeed


class SimulatedDistanceSensor:
    """Reports how far the simulated person stood in that step.

    ``delay``: seconds the reading takes (0: answers at once).
    """

    def __init__(self, participant: ParticipantFeed, delay: float = 0.0) -> None:
        if delay < 0:
            raise ValueError(f"delay must be 0 or more, not {delay}")
        self.participant = participant
        self.delay = delay

    def __enter__(self) -> SimulatedDistanceSensor:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def distance_cm(self, step: int, timeout: float) -> float | None:
        response = self.participant.wait(step, timeout, self.delay)
        return None if response is None else response.distance_cm
