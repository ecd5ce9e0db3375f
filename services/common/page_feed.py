"""What a browser back-end hears of the avatar page, through the web service, on the bus.

``PageFeed`` is one Zenoh session of a back-end (audio, range, vision, motion or voice with
``backend = "browser"``): the newest camera frame, the microphone's sound since a moment, the
page's done reports, and a publisher for the cues it sends the page. Everything is bounded: a frame
replaces the last, the sound is a ring of ``SOUND_KEPT`` samples (and the opening of the page's
current stream, up to ``opening_samples``), done reports are kept for the last cues only.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any, NamedTuple, Self

import numpy as np

import zenoh

from protocol import keys
from protocol.bus import BusSettings, Counters, TypedPublisher, open_session, subscribe
from protocol.codec import BadPayload
from protocol.messages import MIC_RATE, AvatarCue, AvatarDone, CameraFrame, MicAudio

#: the page's sound kept: 20 s (a talk is measured as its sound comes; this is slack for a busy back-end)
SOUND_KEPT = 20 * MIC_RATE
DONE_KEPT = 64


class HeardSound(NamedTuple):
    """One chunk of the page's sound as the feed heard it: ``number`` counts the chunks it heard."""

    number: int
    chunk: MicAudio

    @property
    def samples(self) -> np.ndarray:
        return np.frombuffer(self.chunk.pcm, dtype="<i2").astype(np.int16)


class PageFeed:
    """Open with ``with``; ``topics`` says what to hear: any of "frame", "audio", "done".

    ``opening_samples``: how much of the start of each of the page's sound streams to keep (the energy
    rule's ambient sound); a stream starts where a chunk's ``start`` is 0 or goes back."""

    def __init__(
        self,
        bus: BusSettings,
        robot: str,
        topics: tuple[str, ...],
        cue_service: str | None = None,
        opening_samples: int = 0,
    ) -> None:
        self.bus, self.robot, self.topics, self.cue_service = bus, robot, topics, cue_service
        self.counters = Counters()
        self._changed = threading.Condition()
        self.frame: CameraFrame | None = None
        self.frame_heard = 0.0  # monotonic time the newest frame arrived
        self.sound: collections.deque[HeardSound] = collections.deque()
        self.sound_heard = 0  # chunks heard so far (the next one's index)
        self._sound_samples = 0
        self.opening_samples = opening_samples
        self.streams = 0  # sound streams begun (a page opening its microphone)
        self.opening: list[np.ndarray] = []  # the current stream's first samples, up to opening_samples
        self._opening_length = 0
        self._stream_end: int | None = None  # the index after the current stream's last sample heard
        self._done: collections.OrderedDict[int, AvatarDone] = collections.OrderedDict()
        self._session: zenoh.Session | None = None
        self._subscribers: list[zenoh.Subscriber[None]] = []
        self._cues: TypedPublisher | None = None

    def __enter__(self) -> PageFeed:
        self._session = open_session(self.bus)
        handlers: dict[str, tuple[type, Callable[[Any], None]]] = {
            "frame": (CameraFrame, self._on_frame),
            "audio": (MicAudio, self._on_audio),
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

    def _on_audio(self, chunk: MicAudio) -> None:
        if len(chunk.pcm) % 2:
            raise BadPayload(f"sound of {len(chunk.pcm)} bytes is not 16-bit samples")
        length = len(chunk.pcm) // 2
        with self._changed:
            if self._stream_end is None or chunk.start == 0 or chunk.start < self._stream_end:
                self.streams += 1
                self.opening, self._opening_length = [], 0
            self._stream_end = chunk.start + length
            if self._opening_length < self.opening_samples:
                kept = np.frombuffer(chunk.pcm, dtype="<i2")[: self.opening_samples - self._opening_length]
                self.opening.append(kept.astype(np.int16))
                self._opening_length += len(kept)
            self.sound.append(HeardSound(self.sound_heard, chunk))
            self.sound_heard += 1
            self._sound_samples += length
            while self._sound_samples > SOUND_KEPT:
                self._sound_samples -= len(self.sound.popleft().chunk.pcm) // 2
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

    def sound_from(self, number: int) -> list[HeardSound]:
        """The chunks of sound heard from the ``number``-th on (those still kept)."""
        with self._changed:
            return [heard for heard in self.sound if heard.number >= number]

    def stream_opening(self) -> tuple[int, np.ndarray] | None:
        """The current stream's number and its first ``opening_samples``, once that many are heard."""
        with self._changed:
            if not self.streams or self._opening_length < self.opening_samples:
                return None
            return self.streams, np.concatenate(self.opening) if self.opening else np.empty(0, np.int16)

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
        self,
        bus: BusSettings | None,
        robot: str,
        topics: tuple[str, ...],
        cue_service: str | None = None,
        opening_samples: int = 0,
    ) -> None:
        self.feed = PageFeed(bus or BusSettings(), robot, topics, cue_service, opening_samples)
        self.bus_counters = self.feed.counters  # what it dropped shows in `manami status`

    def __enter__(self) -> Self:
        self.feed.__enter__()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.feed.__exit__(kind, error, trace)
