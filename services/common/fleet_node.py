"""The node of every service: one session serving the robots it is given, one subscriber per key for all.

``FleetNode`` (the ``Node`` of services/common/service.py on the bus) serves a fleet (the simulated
sensors, the simulated participant, the learner host) or one robot (``only``): it subscribes once to ``manami/*/<publisher>/<topic>`` and hands each valid message
with the robot it belongs to; a message for a robot it does not serve is ignored (another process
serves it); one whose robot id differs from its key's is dropped and counted. It holds a liveliness
token per robot served and answers ``<service>/status`` for each, from one wildcard queryable.
Robots can be added and removed while it runs.

Zenoh routes a message on a key it has a resource for from a cached route; any other key it
matches against its whole key tree, every robot's tokens included, on every hop: at 1,000 robots
that matching was most of the CPU of the router and of every fleet process. So what a node sends
goes through a publisher declared once per key (``put``: a put 12 times faster at 1,000 robots),
and ``add`` declares the robot's key of each wildcard subscription (delivery 5 times faster). A
declaration costs Zenoh a walk of every robot's keys, in this process and in the router, so ``add``
also declares the publishers of the keys named by ``publishes``: declared lazily, by a robot's first
put, they held up the other robots' steps while a thousand robots took their first.

A single robot is a fleet of one: ``FleetNode(name, config, only=robot)`` (``robot_node``; and
``robots_node``, for a config without ``robots``) serves that robot alone and declares its concrete
keys only, its subscriptions, queryables and publishers (the router's ACL gives a robot's service its
own robot's keys, never ``manami/*/...``), on a session as the config says; its token is declared by
``add``, its status answered from the start.
"""

from __future__ import annotations

import functools
import logging
import queue
import threading
from collections.abc import Callable
from typing import Any, Protocol

import msgspec
import zenoh

from protocol import keys
from protocol.bus import AliveServices, Counters, fetch, open_session, subscribe
from protocol.codec import MAX_PAYLOAD, BadPayload, decode_checked, encode
from protocol.messages import ServiceStatus
from services.common.config import RobotConfig
from services.common.security import check_identity

log = logging.getLogger(__name__)


def any_robot(key: str) -> str:
    """``manami/r1/learner/action`` -> ``manami/*/learner/action``: the key for every robot."""
    root, _, rest = key.split("/", 2)
    return f"{root}/*/{rest}"


def for_robot(key: str, robot: str) -> str:
    """``manami/*/learner/action`` -> ``manami/r1/learner/action``: ``any_robot``'s key for one robot."""
    root, _, rest = key.split("/", 2)
    return f"{root}/{robot}/{rest}"


def served_robots(config: RobotConfig) -> tuple[str, ...]:
    """The robots a service serves: ``config.robots``, or else the one robot ``config.robot``."""
    return tuple(config.robots) or (config.robot,)


class Parameters(Protocol):
    """A query's parameters (``zenoh.Parameters``; a test's ``FakeNode`` hands its own)."""

    def get(self, key: str, default: str | None = None) -> str | None: ...


class RobotPublishers:
    """One robot's publishers, by key. ``lock`` is held by a put through one of them and by their
    undeclaring: zenoh's binding refuses an undeclare during a put on another thread ("Already
    borrowed"), and a put through an undeclared publisher fails. Reentrant: a put delivers to this
    session's own subscribers on the putting thread, and a handler may put again."""

    def __init__(self, by_key: dict[str, zenoh.Publisher]) -> None:
        self.by_key = by_key
        self.lock = threading.RLock()
        self.undeclared = False


class FleetNode:
    """A session serving the robots in ``robots``; declare subscriptions, then ``add`` robots.

    ``only``: the one robot it serves (its concrete keys, no wildcard; see the module's docstring)."""

    def __init__(self, name: str, config: RobotConfig, only: str | None = None) -> None:
        self.name = name
        self.only = only
        self.counters = Counters()
        check_identity(name, config.robot, config.bus.tls)
        # never the lowlatency transport for a fleet: it has no send queue, so an rx thread that answers
        # a burst (a thousand robots' tokens when a node joins) blocks writing while its neighbour does
        # the same; zenoh 1.10 deadlocked so in bench.scale at 1,000 robots. One robot's node takes the
        # config's transport, as a robot's services always did
        self.session = open_session(
            config.bus if only is not None else msgspec.structs.replace(config.bus, lowlatency=False)
        )
        self._lock = threading.Lock()
        self._tokens: dict[str, zenoh.LivelinessToken] = {}
        self._publishers: dict[str, RobotPublishers] = {}
        self.last_step: dict[str, int] = {}
        self._subscribers: list[zenoh.Subscriber[None]] = []
        self._subscribed: list[str] = []  # the wildcard keys subscribed to
        self._published: list[str] = []  # the wildcard keys put to (``publishes``)
        self._keyexprs: dict[str, list[zenoh.KeyExpr]] = {}  # robot -> its keys of those, declared
        self._queryables: list[zenoh.Queryable[None]] = []
        self._closing = False
        self._token_watchers: list[zenoh.Subscriber[None]] = []
        #: more ServiceStatus fields for a robot (the learner host's algorithm and counts; a sensor's back-end)
        self.details: Callable[[str], dict[str, Any]] = lambda robot: {}
        #: messages a robot's core ignored as late or repeated, added to the node's own count
        self.core_stale: Callable[[str], int] = lambda robot: 0
        #: counters of sessions the service's back-ends opened themselves (the browser back-ends')
        self.more_counters: list[Counters] = []
        self.serve(any_robot(keys.status("x", name)), self.status)

    @property
    def robots(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._tokens)

    def serves(self, robot: str) -> bool:
        return robot in self._tokens

    def add(self, robot: str) -> None:
        """Serve ``robot`` from now on: its token says this service is up for it."""
        if self.only is not None and robot != self.only:
            raise ValueError(f"{self.name}: this node serves robot {self.only!r} only, not {robot!r}")
        with self._lock:
            if robot in self._tokens:
                return
            self.last_step.setdefault(robot, 0)
            self._keyexprs[robot] = [self.session.declare_keyexpr(for_robot(key, robot)) for key in self._subscribed]
            publishers = RobotPublishers(
                {for_robot(key, robot): self._declare_publisher(for_robot(key, robot)) for key in self._published}
            )
            self._tokens[robot] = self.session.liveliness().declare_token(keys.alive(robot, self.name))
            # seen by put only now: an answer to what it sends must find the robot served (``_tokens``)
            self._publishers[robot] = publishers
        log.info("%s up for robot %s (%s)", self.name, robot, keys.alive(robot, self.name))

    def remove(self, robot: str) -> None:
        with self._lock:
            token = self._tokens.pop(robot, None)
            publishers = self._publishers.pop(robot, None)
            keyexprs = self._keyexprs.pop(robot, [])
            self.last_step.pop(robot, None)
        self.counters.forget(f"{keys.prefix(robot)}/")
        # closing, the session's close undeclares them: an undeclare while Zenoh's thread still puts an
        # answer through the same publisher fails in zenoh's binding ("Already borrowed"), and the
        # service ended with 1 on its SIGTERM
        if publishers is not None and not self._closing:
            with publishers.lock:
                publishers.undeclared = True
                for publisher in publishers.by_key.values():
                    publisher.undeclare()
        for keyexpr in keyexprs:
            self.session.undeclare(keyexpr)
        if token is not None:
            token.undeclare()
            log.info("%s no longer serves robot %s", self.name, robot)

    def declared(self, robot: str) -> dict[str, tuple[str, ...]]:
        """What this node holds declared on Zenoh for ``robot``: the keys of its ``publishers`` and its
        keys of the wildcard ``subscriptions`` (both undeclared by ``remove``)."""
        with self._lock:
            publishers = self._publishers.get(robot)
            return {
                "publishers": tuple(sorted(publishers.by_key if publishers is not None else ())),
                "subscriptions": tuple(sorted(str(keyexpr) for keyexpr in self._keyexprs.get(robot, []))),
            }

    def status(self, robot: str) -> ServiceStatus:
        return robot_status(
            self.name,
            robot,
            self.last_step.get(robot, 0),
            [self.counters, *self.more_counters],
            self.core_stale(robot),
            self.details(robot),
            mine_only=self.only is None,
        )

    def serve(self, key: str, answer: Callable[[str], Any | None]) -> None:
        """Answer gets on ``key`` (``manami/*/...``, one queryable for every robot) for each robot served
        that a get covers, with ``answer(robot)``: a message, or ``None`` for no reply."""
        self.serve_asked(key, lambda robot, parameters: answer(robot))

    def serve_asked(self, key: str, answer: Callable[[str, Parameters], Any | None]) -> None:
        """``serve`` with the get's parameters: ``answer(robot, parameters)``. One robot's node answers
        from the start, a fleet's for the robots ``add``-ed."""

        def callback(query: zenoh.Query) -> None:
            try:
                for robot in (self.only,) if self.only is not None else sorted(self.robots):
                    mine = for_robot(key, robot)
                    if query.key_expr.intersects(zenoh.KeyExpr(mine)):
                        message = answer(robot, query.parameters)
                        if message is not None:
                            query.reply(mine, encode(message))
            except Exception:
                log.exception("answering a query on %s failed", key)

        where = key if self.only is None else for_robot(key, self.only)
        self._queryables.append(
            self.session.declare_queryable(where, zenoh.handlers.Callback(callback, indirect=False))
        )

    def fetch(self, key: str, kind: Any, parameters: str, timeout: float) -> Any | None:
        """The first valid ``kind`` reply to a get on ``key?parameters`` within ``timeout`` s, else ``None``."""
        return fetch(self.session, key, kind, parameters, timeout, self.counters)

    def watch_services(self, robot: str, on_change: Callable[[str, bool], None]) -> AliveServices:
        """``robot``'s services whose liveliness tokens are up; ``on_change(service, up)`` on each change."""
        return AliveServices(self.session, robot, on_change=on_change)

    def stepped(self, robot: str, step: int) -> None:
        """``robot``'s last step handled is ``step`` (its status's)."""
        self.last_step[robot] = step

    def subscribe(self, key: str, kind: Any, handler: Callable[[Any], None]) -> None:
        """Hand each valid ``kind`` message on ``key`` (``*`` for the robot) to ``handler``, for robots served.

        One robot's node subscribes to that robot's key, and hands on what comes before ``add`` too."""
        if self.only is not None:
            self._subscribers.append(
                subscribe(self.session, for_robot(key, self.only), kind, handler, self.counters, self.only)
            )
            return

        def callback(sample: zenoh.Sample) -> None:
            where = str(sample.key_expr)
            robot = keys.robot_of_key(where)
            if robot not in self._tokens:
                return  # another process's robot
            try:
                size = len(sample.payload)
                if size > MAX_PAYLOAD:
                    raise BadPayload(f"payload of {size} bytes is over the {MAX_PAYLOAD}-byte limit")
                message = decode_checked(sample.payload.to_bytes(), kind)
                if getattr(message, "robot", robot) != robot:
                    raise BadPayload(f"robot {message.robot!r} does not match the key's robot {robot!r}")
            except BadPayload as exc:
                self.counters.drop(where, str(exc))
                return
            try:
                handler(message)
            except queue.Full:
                self.counters.drop(where, "the service's inbox is full (a flood): message dropped")
                return
            except Exception:
                log.exception("handling a message on %s failed", where)
            self.counters.receive(where)

        self._subscribers.append(
            self.session.declare_subscriber(key, zenoh.handlers.Callback(callback, indirect=False))
        )
        self._subscribed.append(key)
        with self._lock:
            for robot, declared in self._keyexprs.items():
                declared.append(self.session.declare_keyexpr(for_robot(key, robot)))

    def watch_tokens(self, key: str, on_token: Callable[[str, bool], None]) -> None:
        """``on_token(token key, up)`` for each liveliness token on ``key`` (``*`` for the robot), those
        up already first; until ``unwatch_tokens`` or ``close``."""

        def callback(sample: zenoh.Sample) -> None:
            on_token(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        self._token_watchers.append(
            self.session.liveliness().declare_subscriber(
                key, zenoh.handlers.Callback(callback, indirect=False), history=True
            )
        )

    def unwatch_tokens(self) -> None:
        while self._token_watchers:
            self._token_watchers.pop().undeclare()

    def publishes(self, key: str) -> None:
        """Declare now, for each robot it serves or will serve, the publisher of ``key`` (``*`` for the
        robot): a first put would otherwise declare it in the middle of that robot's step."""
        self._published.append(key)
        with self._lock:
            for robot in self._tokens:
                publishers = self._publishers[robot]
                with publishers.lock:
                    if for_robot(key, robot) not in publishers.by_key:
                        publishers.by_key[for_robot(key, robot)] = self._declare_publisher(for_robot(key, robot))

    def _declare_publisher(self, key: str) -> zenoh.Publisher:
        return self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)

    def put(self, key: str, message: Any) -> None:
        """Publish ``message`` on ``key`` (``manami/<robot>/...``) through the key's publisher, declared
        with its robot (``publishes``) or else on its first use, and undeclared with its robot; BLOCK
        congestion control, as every manami publisher. For a robot not served (a late answer after
        ``remove``) it is a plain put: a publisher kept for it would outlive the robot."""
        publishers = self._publishers.get(keys.robot_of_key(key))
        try:
            if publishers is not None:
                with publishers.lock:
                    if not publishers.undeclared:  # else the robot was removed as this put began
                        publisher = publishers.by_key.get(key)
                        if publisher is None:
                            publisher = publishers.by_key[key] = self._declare_publisher(key)
                        publisher.put(encode(message))
                        return
            self.session.put(key, encode(message), congestion_control=zenoh.CongestionControl.BLOCK)
        except zenoh.ZError:
            if not self._closing:
                raise
            # an answer given on Zenoh's thread while the node closes (its publisher undeclared): no fault
            log.debug("dropped a put on %s: the node is closing", key)

    def publisher(self, key: str) -> Callable[[Any], None]:
        """A put for ``key`` (any robot's)."""
        return functools.partial(self.put, key)

    def close(self) -> None:
        self._closing = True
        dropped = self.counters.snapshot()[1]
        if dropped:
            log.warning("%s: dropped bad payloads: %s", self.name, dropped)
        self.unwatch_tokens()
        # what comes in first: a message handled while the robots' publishers go would be put on one gone
        for subscriber in self._subscribers:
            subscriber.undeclare()
        for queryable in self._queryables:
            queryable.undeclare()
        for robot in list(self.robots):
            self.remove(robot)
        self.session.close()

    def __enter__(self) -> FleetNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def robot_node(name: str, config: RobotConfig) -> FleetNode:
    """The node of ``config.robot``'s service alone (``only``): its robot's concrete keys, as the router's
    ACL of a robot gives them (the learner of one robot, the web console)."""
    return FleetNode(name, config, only=config.robot)


def robots_node(name: str, config: RobotConfig) -> FleetNode:
    """The node of a service serving ``served_robots(config)``: a fleet's, or one robot's (``robot_node``)."""
    return FleetNode(name, config) if config.robots else robot_node(name, config)


def robot_status(
    service: str,
    robot: str,
    step: int,
    counters: list[Counters],
    core_stale: int,
    details: dict[str, Any],
    mine_only: bool = True,
) -> ServiceStatus:
    """``robot``'s ServiceStatus from the node's ``counters`` (and its back-ends'), ``core_stale`` added to
    their stale count; ``details``: more fields, which win (the learner host's own stale count).
    ``mine_only``: the counts of ``robot``'s keys only (a fleet's node counts every robot's)."""
    received: dict[str, int] = {}
    dropped: dict[str, int] = {}
    stale = core_stale
    for each in counters:
        more_received, more_dropped, more_stale = each.snapshot()
        received, dropped, stale = received | more_received, dropped | more_dropped, stale + more_stale
    if mine_only:
        mine = f"{keys.prefix(robot)}/"
        received = {k: v for k, v in received.items() if k.startswith(mine)}
        dropped = {k: v for k, v in dropped.items() if k.startswith(mine)}
    fields: dict[str, Any] = {"stale": stale, **details}
    return ServiceStatus(robot=robot, step=step, service=service, received=received, dropped=dropped, **fields)
