"""The simulated participant's responses as a simulated sensor back-end hears them.

The sensor service fills it from ``participant/response``; its simulated back-end waits in it for
the response of the step it was asked about, so the service runs the same code path as on a robot.

A service that has just (re)started can miss a pushed response: the participant's session learns of
the new subscriber a moment after the new service can already be asked for a reading. So while it
waits, the feed also asks (``fetch``: a query on ``participant/response?step=N``, set by the service)
every ``FETCH_INTERVAL`` seconds.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import ClassVar, Self

import msgspec

from protocol.messages import PROBE_STEP, ParticipantResponse
from services.common.options import BackendOptions, NotNegative

KEEP = 32
FETCH_INTERVAL = 0.2

Fetch = Callable[[int, float], ParticipantResponse | None]


class ParticipantFeed:
    def __init__(self, fetch: Fetch | None = None) -> None:
        self._cond = threading.Condition()
        self._by_step: dict[int, ParticipantResponse] = {}
        self.fetch = fetch
        self._cancelled = False

    def put(self, response: ParticipantResponse) -> None:
        if response.step == PROBE_STEP:  # a stance is asked afresh each time: a gone person shows nobody
            return
        with self._cond:
            self._by_step[response.step] = response
            if len(self._by_step) > KEEP:
                for step in sorted(self._by_step)[: len(self._by_step) - KEEP]:
                    del self._by_step[step]
            self._cond.notify_all()

    def cancel(self) -> None:
        """End every wait now and from now on (from any thread): the service is stopping."""
        with self._cond:
            self._cancelled = True
            self._cond.notify_all()

    def has(self, step: int) -> bool:
        """Whether the response of ``step`` is in (a read of it then does not wait)."""
        with self._cond:
            return step in self._by_step

    def _get(self, step: int) -> ParticipantResponse | None:
        with self._cond:
            return self._by_step.get(step)

    def wait(self, step: int, timeout: float, delay: float = 0.0) -> ParticipantResponse | None:
        """The response of ``step``, waiting up to ``timeout`` s for it; ``None`` if it does not come.

        ``delay``: seconds a simulated sensor then takes to read it (cut short at ``timeout``).
        After ``cancel``, ``None`` at once.
        """
        deadline = time.monotonic() + timeout
        while True:
            response = self._get(step)
            if response is not None:
                if delay:
                    finish = min(time.monotonic() + delay, deadline)
                    with self._cond:
                        while not self._cancelled and time.monotonic() < finish:
                            self._cond.wait(finish - time.monotonic())
                return None if self._cancelled else response
            left = deadline - time.monotonic()
            if left <= 0 or self._cancelled:
                return None
            if self.fetch is not None:
                fetched = self.fetch(step, min(left, FETCH_INTERVAL))
                if fetched is not None and fetched.step == step:
                    self.put(fetched)
                    return fetched
            with self._cond:
                if step not in self._by_step and not self._cancelled:
                    self._cond.wait(max(0.0, min(deadline - time.monotonic(), FETCH_INTERVAL)))


class SimulatedOptions(BackendOptions, frozen=True):
    """The simulated sensors' options (``[audio.options]``, ``[range.options]``, ``[vision.options]``)."""

    #: seconds the reading takes (0: answers at once, as the benchmark wants)
    delay: NotNegative = 0.0


class SimulatedSensor:
    """What the simulated sensor back-ends share: they report a field of the participant's response.

    Options: ``SimulatedOptions``; the service hands it the feed it fills (``participant``).
    """

    Options: ClassVar[type[msgspec.Struct]] = SimulatedOptions
    provided: ClassVar[tuple[str, ...]] = ("participant",)

    def __init__(self, options: SimulatedOptions, *, participant: ParticipantFeed) -> None:
        self.participant = participant
        self.delay = options.delay

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def describe(self) -> str:
        return "simulated: the simulated participant's responses" + (f", {self.delay:g} s each" if self.delay else "")

    def response(self, step: int, timeout: float) -> ParticipantResponse | None:
        return self.participant.wait(step, timeout, self.delay)
