"""The simulated participant's responses as a simulated sensor back-end hears them.

The sensor service fills it from ``participant/response``; its simulated back-end waits in it for
the response of the step it was asked about, so the service runs the same code path as on a robot.
"""

from __future__ import annotations

import threading
import time

from protocol.messages import ParticipantResponse

KEEP = 32


class ParticipantFeed:
    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._by_step: dict[int, ParticipantResponse] = {}

    def put(self, response: ParticipantResponse) -> None:
        with self._cond:
            self._by_step[response.step] = response
            if len(self._by_step) > KEEP:
                for step in sorted(self._by_step)[: len(self._by_step) - KEEP]:
                    del self._by_step[step]
            self._cond.notify_all()

    def wait(self, step: int, timeout: float) -> ParticipantResponse | None:
        """The response of ``step``, waiting up to ``timeout`` s for it; ``None`` if it does not come."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while step not in self._by_step:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            return self._by_step[step]
