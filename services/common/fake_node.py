"""An in-memory node for tests of a service's main loop, without a router (as dora's ``MockNode``):
the test gives the inputs (``deliver``, ``set_alive``), the node records the outputs (``published``).

Pass it to a main loop as its ``node_factory`` (``lambda name, config: node``). A delivered message
goes through the same codec as on the bus (protocol/codec.py), so what the loop's handler receives
is what a real subscriber would hand it; a payload the codec refuses is counted as dropped.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

from protocol.bus import Counters
from protocol.codec import BadPayload, decode_checked, encode


class FakeAlive:
    """The services alive, in memory: what ``AliveServices`` is on the bus."""

    def __init__(self, on_change: Callable[[str, bool], None] | None) -> None:
        self._alive: set[str] = set()
        self._lock = threading.Lock()
        self._on_change = on_change

    def set(self, service: str, up: bool) -> None:
        with self._lock:
            (self._alive.add if up else self._alive.discard)(service)
        if self._on_change is not None:
            self._on_change(service, up)

    def __contains__(self, service: object) -> bool:
        with self._lock:
            return service in self._alive

    def current(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._alive)

    def wait_for(self, services: Iterable[str], timeout: float, stop: threading.Event | None = None) -> frozenset[str]:
        wanted, deadline = set(services), time.monotonic() + timeout
        stop = stop or threading.Event()
        while True:
            missing = frozenset(wanted - self.current())
            if not missing or time.monotonic() >= deadline or stop.wait(0.01):
                return missing


class _RecordingPublisher:
    def __init__(self, node: FakeNode, key: str) -> None:
        self.node, self.key = node, key

    def put(self, message: Any) -> None:
        self.node._record(self.key, message)


class FakeNode:
    """A service's node in memory. ``alive``: the services up from the start."""

    def __init__(self, name: str, robot: str = "manami", alive: Iterable[str] = ()) -> None:
        self.name = name
        self.robot = robot
        self.last_step = 0
        self.core_stale: Callable[[], int] = lambda: 0
        self.core_failed: Callable[[], int] = lambda: 0
        self.core_details: Callable[[], dict[str, Any]] = dict
        self.more_counters: list[Counters] = []
        self.announced = threading.Event()
        self.closed = False
        self.dropped: list[tuple[str, str]] = []
        self._initially_alive = tuple(alive)
        self._handlers: dict[str, list[tuple[Any, Callable[[Any], None]]]] = {}
        self._answers: dict[str, Callable[[Any], Any | None]] = {}
        self._watchers: list[FakeAlive] = []
        self._outputs: list[tuple[str, Any]] = []
        self._changed = threading.Condition()

    # --- what a main loop calls (services/common/service.py: Node) ---------------------------
    def subscribe(self, key: str, kind: Any, handler: Callable[[Any], None]) -> None:
        self._handlers.setdefault(key, []).append((kind, handler))

    def serve(self, key: str, answer: Callable[[Any], Any | None]) -> None:
        self._answers[key] = answer

    def publisher(self, key: str) -> _RecordingPublisher:
        return _RecordingPublisher(self, key)

    def watch_alive(self, on_change: Callable[[str, bool], None] | None = None) -> FakeAlive:
        watcher = FakeAlive(on_change)
        for service in self._initially_alive:
            watcher.set(service, True)
        self._watchers.append(watcher)
        return watcher

    def announce(self) -> None:
        self.announced.set()

    def __enter__(self) -> FakeNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.closed = True

    # --- what a test calls --------------------------------------------------------------------
    def deliver(self, key: str, message: Any) -> int:
        """Hand ``message`` to every subscriber of ``key`` (from the test's thread, as Zenoh's own
        thread would); returns how many took it. Refused payloads and a full inbox count as dropped."""
        taken = 0
        for kind, handler in self._handlers.get(key, []):
            try:
                decoded = decode_checked(encode(message), kind)
                handler(decoded)
                taken += 1
            except BadPayload as exc:
                self.dropped.append((key, str(exc)))
            except queue.Full:
                self.dropped.append((key, "the service's inbox is full"))
        return taken

    def set_alive(self, service: str, up: bool) -> None:
        """A service's liveliness token appears (``up``) or goes."""
        self._initially_alive = tuple(s for s in self._initially_alive if s != service) + ((service,) if up else ())
        for watcher in self._watchers:
            watcher.set(service, up)

    def query(self, key: str, parameters: Any = None) -> Any | None:
        return self._answers[key](parameters)

    def published(self, key: str | None = None) -> list[Any]:
        """What was put (on ``key``), in order."""
        with self._changed:
            return [message for k, message in self._outputs if key is None or k == key]

    def wait_published(self, key: str, count: int = 1, timeout: float = 10.0) -> list[Any]:
        """Wait until ``count`` messages were put on ``key``; all of them. Raises TimeoutError."""
        with self._changed:
            if not self._changed.wait_for(lambda: len(self._on(key)) >= count, timeout):
                raise TimeoutError(f"{self.name}: {len(self._on(key))} of {count} messages on {key} in {timeout:g} s")
            return self._on(key)

    def _on(self, key: str) -> list[Any]:
        return [message for k, message in self._outputs if k == key]

    def _record(self, key: str, message: Any) -> None:
        with self._changed:
            self._outputs.append((key, message))
            self._changed.notify_all()
