"""An in-memory node for tests of a service's main loop, without a router (as dora's ``MockNode``):
the test gives the inputs (``deliver``, ``set_alive``), the node records the outputs (``published``).

Pass it to a main loop as its ``node_factory`` (``lambda name, config: node``). A delivered message
goes through the same codec as on the bus (protocol/codec.py), so what the loop's handler receives
is what a real subscriber would hand it; a payload the codec refuses is counted as dropped.

It is both nodes: the ``RobotsNode`` of the sensors', actuators' and participant's one loop (keys
for any robot, ``manami/*/...``: a message is handed on for the robots ``add``-ed, as ``FleetNode``
does) and the learner's single-robot ``Node`` (services/common/service.py).
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

from protocol import keys
from protocol.bus import Counters
from protocol.codec import BadPayload, decode_checked, encode
from protocol.messages import ServiceStatus
from services.common.fleet_node import any_robot, robot_status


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
        self.core_stale: Callable[..., int] = lambda *robot: 0  # the Node's (), the RobotsNode's (robot)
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
        # the RobotsNode's (services/common/service.py)
        self.counters = Counters()
        self.details: Callable[[str], dict[str, Any]] = lambda robot: {}
        self.served: list[str] = []  # the robots ``add``-ed, in order
        self.steps: dict[str, int] = {}  # robot -> the last step it handled (``stepped``)
        self.declared: list[str] = []  # the keys subscribed to, served and published (``publishes``)
        #: what a ``fetch`` gets: ``answer(key, parameters)``, ``None`` for no reply (the default)
        self.fetch_answer: Callable[[str, str], Any | None] = lambda key, parameters: None
        self.fetched: list[tuple[str, str]] = []
        self._asked: dict[str, Callable[[str, Any], Any | None]] = {}
        self._robot_watchers: dict[str, list[FakeAlive]] = {}

    # --- what a main loop calls (services/common/service.py: Node) ---------------------------
    def subscribe(self, key: str, kind: Any, handler: Callable[[Any], None]) -> None:
        self._handlers.setdefault(key, []).append((kind, handler))
        self.declared.append(key)

    def serve(self, key: str, answer: Callable[[Any], Any | None]) -> None:
        self._answers[key] = answer
        self.declared.append(key)

    # --- what the one loop of sensors, actuators and the participant calls besides (RobotsNode) ---
    def serve_asked(self, key: str, answer: Callable[[str, Any], Any | None]) -> None:
        self._asked[key] = answer
        self.declared.append(key)

    def publishes(self, key: str) -> None:
        self.declared.append(key)

    def put(self, key: str, message: Any) -> None:
        self._record(key, message)

    def fetch(self, key: str, kind: Any, parameters: str, timeout: float) -> Any | None:
        self.fetched.append((key, parameters))
        answer = self.fetch_answer(key, parameters)
        return None if answer is None else decode_checked(encode(answer), kind)

    def watch_services(self, robot: str, on_change: Callable[[str, bool], None]) -> FakeAlive:
        watcher = FakeAlive(on_change)
        for service in self._initially_alive:
            watcher.set(service, True)
        self._robot_watchers.setdefault(robot, []).append(watcher)
        return watcher

    def stepped(self, robot: str, step: int) -> None:
        self.steps[robot] = step

    def add(self, robot: str) -> None:
        self.served.append(robot)
        self.announced.set()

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
        robot = keys.robot_of_key(key)
        # a RobotsNode's subscription (``manami/*/...``) takes it for a robot served, as FleetNode's
        anyone = self._handlers.get(any_robot(key), []) if robot in self.served and any_robot(key) != key else []
        for kind, handler in self._handlers.get(key, []) + anyone:
            try:
                decoded = decode_checked(encode(message), kind)
                if anyone and getattr(decoded, "robot", robot) != robot:
                    raise BadPayload(f"robot {decoded.robot!r} does not match the key's robot {robot!r}")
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
        for watcher in self._watchers + [w for each in self._robot_watchers.values() for w in each]:
            watcher.set(service, up)

    def set_alive_for(self, robot: str, service: str, up: bool) -> None:
        """``robot``'s ``service``'s liveliness token appears (``up``) or goes (a RobotsNode's watchers)."""
        for watcher in self._robot_watchers.get(robot, []):
            watcher.set(service, up)

    def query(self, key: str, parameters: Any = None) -> Any | None:
        """The answer to a get on ``key``: the learner's ``serve`` is handed the parameters, a RobotsNode's
        ``serve`` the robot, its ``serve_asked`` both."""
        if key in self._answers:
            return self._answers[key](parameters)
        robot = keys.robot_of_key(key)
        if any_robot(key) in self._asked:
            return self._asked[any_robot(key)](robot, parameters)
        return self._answers[any_robot(key)](robot)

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


class FakeFleetNode:
    """``FleetNode`` in memory (services/common/fleet_node.py), for tests of the learner host: the test
    gives the inputs (``deliver``, ``set_alive``), the node records the outputs (``published``), as
    ``FakeNode`` does. ``alive``: the services of ``robot`` whose tokens are up from the start."""

    def __init__(self, name: str, robot: str = "manami", alive: Iterable[str] = ()) -> None:
        self.name = name
        self.robot = robot
        self.last_step: dict[str, int] = {}
        self.details: Callable[[str], dict[str, Any]] = lambda robot: {}
        self.closed = False
        self.dropped: list[tuple[str, str]] = []
        self._served: set[str] = set()
        self._tokens: set[str] = {keys.alive(robot, service) for service in alive}
        self._watchers: list[tuple[str, Callable[[str, bool], None]]] = []
        self._handlers: dict[str, list[tuple[Any, Callable[[Any], None]]]] = {}
        self._answers: dict[str, Callable[[str], Any | None]] = {}
        self._outputs = FakeNode(name, robot)  # what was put, and the waits on it

    # --- what the learner host calls (FleetNode's) ----------------------------------------------
    def add(self, robot: str) -> None:
        self._served.add(robot)
        self.last_step.setdefault(robot, 0)
        self._token(keys.alive(robot, self.name), True)

    def remove(self, robot: str) -> None:
        if robot in self._served:
            self._served.discard(robot)
            self.last_step.pop(robot, None)
            self._token(keys.alive(robot, self.name), False)

    def subscribe(self, key: str, kind: Any, handler: Callable[[Any], None]) -> None:
        self._handlers.setdefault(key, []).append((kind, handler))

    def publishes(self, key: str) -> None:
        pass

    def serve(self, key: str, answer: Callable[[str], Any | None]) -> None:
        self._answers[key] = answer

    def put(self, key: str, message: Any) -> None:
        self._outputs._record(key, message)

    def watch_tokens(self, key: str, on_token: Callable[[str, bool], None]) -> None:
        self._watchers.append((key, on_token))
        for token in sorted(self._tokens):
            if _covers(key, token):
                on_token(token, True)

    def unwatch_tokens(self) -> None:
        self._watchers.clear()

    def __enter__(self) -> FakeFleetNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.unwatch_tokens()
        self.closed = True

    # --- what a test calls --------------------------------------------------------------------
    def deliver(self, key: str, message: Any) -> int:
        """Hand ``message`` to each subscriber whose key covers ``key``, for a robot served (as Zenoh's
        thread would); returns how many took it. Refused payloads count as dropped."""
        robot, taken = keys.robot_of_key(key), 0
        if robot not in self._served:
            return 0  # another process's robot
        for pattern, handlers in list(self._handlers.items()):
            if not _covers(pattern, key):
                continue
            for kind, handler in handlers:
                try:
                    decoded = decode_checked(encode(message), kind)
                    if getattr(decoded, "robot", robot) != robot:
                        raise BadPayload(f"robot {decoded.robot!r} does not match the key's robot {robot!r}")
                except BadPayload as exc:
                    self.dropped.append((key, str(exc)))
                    continue
                handler(decoded)
                taken += 1
        return taken

    def set_alive(self, service: str, up: bool, robot: str | None = None) -> None:
        """A service's liveliness token (of ``robot``, else the node's) appears (``up``) or goes."""
        self._token(keys.alive(robot or self.robot, service), up)

    def query(self, key: str) -> Any | None:
        """A get on ``key`` (a robot's): the answer of the queryable that covers it, for a robot served."""
        robot = keys.robot_of_key(key)
        for pattern, answer in self._answers.items():
            if _covers(pattern, key) and robot in self._served:
                return answer(robot)
        return None

    def published(self, key: str | None = None) -> list[Any]:
        return self._outputs.published(key)

    def listened(self) -> list[str]:
        """Every key it subscribed to, answers gets on or watches tokens on, sorted."""
        return sorted({*self._handlers, *self._answers, *(key for key, _ in self._watchers)})

    def wait_published(self, key: str, count: int = 1, timeout: float = 10.0) -> list[Any]:
        return self._outputs.wait_published(key, count, timeout)

    def _token(self, key: str, up: bool) -> None:
        (self._tokens.add if up else self._tokens.discard)(key)
        for pattern, on_token in list(self._watchers):
            if _covers(pattern, key):
                on_token(key, up)


def _covers(pattern: str, key: str) -> bool:
    """Whether the key expression ``pattern`` (its ``*`` one segment each) covers ``key``."""
    wanted, given = pattern.split("/"), key.split("/")
    return len(wanted) == len(given) and all(w in ("*", g) for w, g in zip(wanted, given, strict=True))
