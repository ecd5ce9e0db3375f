"""The simulated participant's talk, heard over the bus (``participant/response``)."""

from __future__ import annotations

from services.common.participant_feed import ParticipantFeed


class SimulatedTalkSensor:
    """Reports the talk length the simulated person answered with in that step.

    ``delay``: seconds the reading takes (0: answers at once, as the benchmark wants).
    """

    def __init__(self, participant: ParticipantFeed, delay: float = 0.0) -> None:
        if delay < 0:
            raise ValueError(f"delay must be 0 or more, not {delay}")
        self.participant = participant
        self.delay = delay

    def __enter__(self) -> SimulatedTalkSensor:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def talk_seconds(self, step: int, timeout: float) -> float | None:
        response = self.participant.wait(step, timeout, self.delay)
        return None if response is None else response.talk_seconds
