"""What a browser back-end hears of the avatar page, through the web service, on the bus.

``PageFeed`` is one Zenoh session of a back-end (audio, range, vision, motion or voice with
``backend = "browser"``): the newest camera frame, the microphone levels since a moment, the page's
done reports, and a publisher for the cues it sends the page. Everything is bounded: a frame
replaces the last, levels are a ring, done reports are kept for the last cues only.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any, Self

import zenoh

from protocol import keys
from protocol.bus import BusSettings, Counters, TypedPublisher, open_session, subscribe
from protocol.messages import AvatarCue, AvatarDone, CameraFrame, MicLevel

#: levels kept: 2 minutes at the page's 10 a second (a talk is measured up to 60 s)
LEVELS_KEPT = 1200
DONE_KEPT = 64


class PageFeed:
    """Open with ``with``; ``topics`` says what to hear: any of "frame", "level", "done"."""

    def __init__(self, bus: BusSettings, robot: str, topics: tuple[str, ...], cue_service: str | None = None) -> None:
        self.bus, self.robot, self.topics, self.cue_service = bus, robot, topics, cue_service
        self.counters = Counters()
        self._changed = threading.Condition()
        self.frame: CameraFrame | None = None
        self.frame_heard = 0.0  # monotonic time the newest frame arrived
        self.levels: collections.deque[tuple[float, MicLevel]] = collections.deque(maxlen=LEVELS_KEPT)
        self._done: collections.OrderedDict[int, AvatarDone] = collections.OrderedDict()
        self._session: zenoh.Session | None = None
        self._subscribers: list[zenoh.Subscriber[None]] = []
        self._cues: TypedPublisher | None = None

    def __enter__(self) -> PageFeed:
        self._session = open_session(self.bus)
        handlers: dict[str, tuple[type, Callable[[Any], None]]] = {
            "frame": (CameraFrame, self._on_frame),
            "level": (MicLevel, self._on_level),
            "done": (AvatarDone, self._on_done),
        }
        for topic in self.topics:
            kind, handler = handlers[topic]
            self._subscribers.append(
                subscribe(self._session, keys.web(self.robot, topic), kind, handler, self.counters, self.robot)
            )
        if self.cue_service is not None:
            self._cues = TypedPublisher(self._session, keys.cue(self.robot, self.cue_service))
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._subscribers.clear()
        if self._session is not None:
            self._session.close()
            self._session = None

    # --- from Zenoh's thread ----------------------------------------------------------------
    def _on_frame(self, frame: CameraFrame) -> None:
        with self._changed:
            self.frame, self.frame_heard = frame, time.monotonic()
            self._changed.notify_all()

    def _on_level(self, level: MicLevel) -> None:
        with self._changed:
            self.levels.append((time.monotonic(), level))
            self._changed.notify_all()

    def _on_done(self, done: AvatarDone) -> None:
        if done.part != self.cue_service:
            return
        with self._changed:
            self._done[done.cue] = done
            while len(self._done) > DONE_KEPT:
                self._done.popitem(last=False)
            self._changed.notify_all()

    # --- for the back-end ---------------------------------------------------------------------
    def wait(self, predicate: Any, deadline: float) -> Any:
        """Wait until ``predicate()`` (called under the lock) is truthy or ``deadline`` (monotonic)."""
        with self._changed:
            while True:
                value = predicate()
                if value or time.monotonic() >= deadline:
                    return value
                self._changed.wait(max(0.0, min(deadline - time.monotonic(), 0.5)))

    def frame_after(self, since: float, deadline: float) -> CameraFrame | None:
        """The first frame heard after ``since`` (monotonic), waiting until ``deadline``."""
        frame: CameraFrame | None = self.wait(
            lambda: self.frame if self.frame is not None and self.frame_heard > since else None, deadline
        )
        return frame

    def heard_levels(self, since: float = 0.0) -> list[tuple[float, MicLevel]]:
        """``(heard at, level)`` of the levels heard after ``since`` (monotonic)."""
        with self._changed:
            return [(heard, level) for heard, level in self.levels if heard > since]

    def send_cue(self, cue: AvatarCue) -> None:
        assert self._cues is not None, "PageFeed: no cue_service given"
        self._cues.put(cue)

    def done_for(self, cue: int, deadline: float, stop: threading.Event | None = None) -> AvatarDone | None:
        """The page's report of ``cue``, waiting until ``deadline`` or until ``stop`` is set."""
        found = self.wait(lambda: self._done.get(cue) or (stop is not None and stop.is_set()), deadline)
        return found if isinstance(found, AvatarDone) else None

    def interrupt(self) -> None:
        """Wake every wait (a stop from another thread re-checks its predicate)."""
        with self._changed:
            self._changed.notify_all()


class PageBackend:
    """A browser back-end's one ``PageFeed``, opened and closed with the back-end by ``with``."""

    def __init__(
        self, bus: BusSettings | None, robot: str, topics: tuple[str, ...], cue_service: str | None = None
    ) -> None:
        self.feed = PageFeed(bus or BusSettings(), robot, topics, cue_service)
        self.bus_counters = self.feed.counters  # what it dropped shows in `manami status`

    def __enter__(self) -> Self:
        self.feed.__enter__()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.feed.__exit__(kind, error, trace)
