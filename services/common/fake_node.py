"""An in-memory node for tests of a service's one loop, without a router (as dora's ``MockNode``):
the test gives the inputs (``deliver``, ``set_alive``), the node records the outputs (``published``).

It is the ``Node`` of services/common/service.py, as ``FleetNode`` is on the bus: the one node of the
sensors', actuators', participant's and learner's loops. Pass it to a loop as its ``node_factory``
(``lambda name, config: node``). Keys are given for one robot (``manami/r1/...``: handed on at once,
as one robot's ``FleetNode`` does) or for any (``manami/*/...``: handed on for the robots ``add``-ed,
as a fleet's does). A delivered message goes through the same codec as on the bus (protocol/codec.py),
so what the loop's handler receives is what a real subscriber would hand it; a payload the codec
refuses, or whose robot is not its key's, is counted as dropped.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from protocol import keys
from protocol.bus import Counters
from protocol.codec import BadPayload, decode_checked, encode
from protocol.messages import ServiceStatus
from services.common.fleet_node import robot_status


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


class FakeNode:
    """A service's node in memory. ``alive``: the services whose tokens are up from the start, for
    every robot (``robot``, the node's own, and each robot it serves or watches)."""

    def __init__(self, name: str, robot: str = "manami", alive: Iterable[str] = ()) -> None:
        self.name = name
        self.robot = robot
        self.counters = Counters()
        self.more_counters: list[Counters] = []
        self.details: Callable[[str], dict[str, Any]] = lambda robot: {}
        self.core_stale: Callable[[str], int] = lambda robot: 0
        self.announced = threading.Event()  # set by the first ``add``
        self.closed = False
        self.dropped: list[tuple[str, str]] = []
        self.served: list[str] = []  # the robots ``add``-ed and not removed, in order
        self.steps: dict[str, int] = {}  # robot -> the last step it handled (``stepped``)
        self.declared: list[str] = []  # the keys subscribed to, served and published (``publishes``)
        #: what a ``fetch`` gets: ``answer(key, parameters)``, ``None`` for no reply (the default)
        self.fetch_answer: Callable[[str, str], Any | None] = lambda key, parameters: None
        self.fetched: list[tuple[str, str]] = []
        self._handlers: dict[str, list[tuple[Any, Callable[[Any], None]]]] = {}
        self._answers: dict[str, Callable[[str, Any], Any | None]] = {}
        self._everywhere: set[str] = set(alive)  # the services up for every robot (``set_alive`` without one)
        self._robots: set[str] = set()  # the robots whose tokens are kept (known)
        self._tokens: set[str] = set()  # the liveliness tokens up
        self._service_watchers: dict[str, list[FakeAlive]] = {}  # robot -> its ``watch_services``
        self._token_watchers: list[tuple[str, Callable[[str, bool], None]]] = []
        self._outputs: list[tuple[str, Any]] = []
        self._changed = threading.Condition()
        self._know(robot)

    # --- what a service's loop calls (services/common/service.py: Node) -----------------------
    def subscribe(self, key: str, kind: Any, handler: Callable[[Any], None]) -> None:
        self._handlers.setdefault(key, []).append((kind, handler))
        self.declared.append(key)

    def serve(self, key: str, answer: Callable[[str], Any | None]) -> None:
        self._answers[key] = lambda robot, parameters: answer(robot)
        self.declared.append(key)

    def serve_asked(self, key: str, answer: Callable[[str, Any], Any | None]) -> None:
        self._answers[key] = answer
        self.declared.append(key)

    def publishes(self, key: str) -> None:
        self.declared.append(key)

    def put(self, key: str, message: Any) -> None:
        with self._changed:
            self._outputs.append((key, message))
            self._changed.notify_all()

    def fetch(self, key: str, kind: Any, parameters: str, timeout: float) -> Any | None:
        self.fetched.append((key, parameters))
        answer = self.fetch_answer(key, parameters)
        return None if answer is None else decode_checked(encode(answer), kind)

    def watch_services(self, robot: str, on_change: Callable[[str, bool], None]) -> FakeAlive:
        self._know(robot)
        watcher = FakeAlive(on_change)
        for token in sorted(self._tokens):
            if keys.robot_of_key(token) == robot:
                watcher.set(keys.service_of_key(token), True)
        self._service_watchers.setdefault(robot, []).append(watcher)
        return watcher

    def watch_tokens(self, key: str, on_token: Callable[[str, bool], None]) -> None:
        self._token_watchers.append((key, on_token))
        for token in sorted(self._tokens):
            if _covers(key, token):
                on_token(token, True)

    def unwatch_tokens(self) -> None:
        self._token_watchers.clear()

    def stepped(self, robot: str, step: int) -> None:
        self.steps[robot] = step

    def add(self, robot: str) -> None:
        if robot not in self.served:
            self.served.append(robot)
            self._know(robot)
            self._token(keys.alive(robot, self.name), True)
        self.announced.set()

    def remove(self, robot: str) -> None:
        if robot in self.served:
            self.served.remove(robot)
            self.steps.pop(robot, None)
            self._token(keys.alive(robot, self.name), False)

    def status(self, robot: str) -> ServiceStatus:
        """``robot``'s status as ``FleetNode`` composes it (the node's stale count, the core's, ``details``)."""
        return robot_status(
            self.name,
            robot,
            self.steps.get(robot, 0),
            [self.counters, *self.more_counters],
            self.core_stale(robot),
            self.details(robot),
        )

    def __enter__(self) -> FakeNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.unwatch_tokens()
        self.closed = True

    # --- what a test calls --------------------------------------------------------------------
    def deliver(self, key: str, message: Any) -> int:
        """Hand ``message`` to every subscriber whose key covers ``key`` (from the test's thread, as
        Zenoh's own thread would): one robot's key at once, any robot's for a robot served. Returns
        how many took it; refused payloads and a full inbox count as dropped."""
        robot, taken = keys.robot_of_key(key), 0
        for pattern, handlers in list(self._handlers.items()):
            if not _covers(pattern, key) or (pattern != key and robot not in self.served):
                continue  # another robot's key, or a robot served by another process
            for kind, handler in handlers:
                try:
                    decoded = decode_checked(encode(message), kind)
                    if getattr(decoded, "robot", robot) != robot:
                        raise BadPayload(f"robot {decoded.robot!r} does not match the key's robot {robot!r}")
                    handler(decoded)
                    taken += 1
                except BadPayload as exc:
                    self.dropped.append((key, str(exc)))
                except queue.Full:
                    self.dropped.append((key, "the service's inbox is full"))
        return taken

    def set_alive(self, service: str, up: bool, robot: str | None = None) -> None:
        """``service``'s liveliness token of ``robot`` (``None``: of every robot) appears (``up``) or goes."""
        if robot is None:
            (self._everywhere.add if up else self._everywhere.discard)(service)
        else:
            self._know(robot)
        for each in sorted(self._robots) if robot is None else [robot]:
            self._token(keys.alive(each, service), up)

    def query(self, key: str, parameters: Any = None) -> Any | None:
        """The answer to a get on ``key`` (a robot's, ``?parameters``) of the queryable that covers it:
        one robot's at once, any robot's for a robot served; ``None`` for no reply."""
        robot = keys.robot_of_key(key)
        for pattern, answer in self._answers.items():
            if _covers(pattern, key) and (pattern == key or robot in self.served):
                return answer(robot, parameters)
        return None

    def listened(self) -> list[str]:
        """Every key it subscribed to, answers gets on or watches tokens on, sorted."""
        return sorted({*self._handlers, *self._answers, *(key for key, _ in self._token_watchers)})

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

    def _know(self, robot: str) -> None:
        """Keep ``robot``'s tokens from now on: those up for every robot are up for it too."""
        if robot not in self._robots:
            self._robots.add(robot)
            for service in sorted(self._everywhere):
                self._token(keys.alive(robot, service), True)

    def _token(self, key: str, up: bool) -> None:
        if (key in self._tokens) == up:
            return
        (self._tokens.add if up else self._tokens.discard)(key)
        for watcher in self._service_watchers.get(keys.robot_of_key(key), []):
            watcher.set(keys.service_of_key(key), up)
        for pattern, on_token in list(self._token_watchers):
            if _covers(pattern, key):
                on_token(key, up)


def _covers(pattern: str, key: str) -> bool:
    """Whether the key expression ``pattern`` (its ``*`` one segment each) covers ``key``."""
    wanted, given = pattern.split("/"), key.split("/")
    return len(wanted) == len(given) and all(w in ("*", g) for w, g in zip(wanted, given, strict=True))


@contextlib.contextmanager
def running(node: FakeNode, loop: Callable[[threading.Event], int], stops_within: float = 10.0) -> Iterator[FakeNode]:
    """A service's loop, ``loop(stop)`` on ``node``, on a thread of its own until the block ends. The
    block begins once the loop has added its robot; at its end the loop must stop within
    ``stops_within`` s of its stop event, return 0 and close its node."""
    stop = threading.Event()
    result: list[int] = []
    thread = threading.Thread(target=lambda: result.append(loop(stop)), name=f"{node.name}-loop", daemon=True)
    thread.start()
    try:
        if not node.announced.wait(10):
            raise AssertionError(f"{node.name}: its loop added no robot within 10 s")
        yield node
    finally:
        stop.set()
        began = time.monotonic()
        thread.join(10)
        took = time.monotonic() - began
    if thread.is_alive() or took >= stops_within:
        raise AssertionError(f"{node.name}: its loop took {took:.2f} s to stop (at most {stops_within} s)")
    if result != [0] or not node.closed:
        raise AssertionError(
            f"{node.name}: its loop returned {result} with its node {'closed' if node.closed else 'open'}"
        )
