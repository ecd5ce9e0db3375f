"""The simulated participant's facial emotion, heard over the bus (``participant/response``)."""

from __future__ import annotations

from protocol.messages import Emotion
from services.common.participant_feed import ParticipantFeed


class SimulatedEmotionSensor:
    """Reports the emotion the simulated person showed in that step.

    ``delay``: seconds the reading takes (0: answers at once).
    """

    def __init__(self, participant: ParticipantFeed, delay: float = 0.0) -> None:
        if delay < 0:
            raise ValueError(f"delay must be 0 or more, not {delay}")
        self.participant = participant
        self.delay = delay

    def __enter__(self) -> SimulatedEmotionSensor:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def emotion(self, step: int, timeout: float) -> Emotion | None:
        response = self.participant.wait(step, timeout, self.delay)
        return None if response is None else response.emotion
