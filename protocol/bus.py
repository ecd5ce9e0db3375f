"""Thin helpers over Zenoh: open a session from settings, publish and subscribe typed messages.

A payload that does not decode, or decodes to values out of range, is dropped: it is counted per
key and logged once (then at most once every ``WARN_INTERVAL`` seconds per key), never raised
into the service. Callbacks run on Zenoh's own thread (``indirect=False``), which saves a thread
hop per message; they must not block, so services hand work to their main thread.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Annotated, Any, Literal

import msgspec
import zenoh

from protocol import keys
from protocol.codec import MAX_PAYLOAD, BadPayload, decode_checked, encode
from protocol.tls import SecurityConfigError, TlsSettings, insert_entries, require_tls_endpoints, tls_config

log = logging.getLogger(__name__)

WARN_INTERVAL = 10.0
#: the largest message Zenoh itself takes in (``transport/link/rx/max_message_size``, default 1 GiB):
#: a larger one is dropped while it is reassembled, before any service sees it, and the link stays
#: up; so a hostile message of a gigabyte cannot make every receiver hold a gigabyte. 16 times
#: ``MAX_PAYLOAD``, the limit services apply to what gets through.
MAX_MESSAGE = 1 << 20


class BusSettings(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """How a process joins the Zenoh network (documented in deploy/manami.toml, section [bus])."""

    mode: Literal["auto", "peer", "client", "router"] = "auto"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    gossip: bool = True
    connect_retry_ms: Annotated[int, msgspec.Meta(ge=10, le=60_000)] = 250
    lease_ms: Annotated[int, msgspec.Meta(ge=500, le=600_000)] = 3000
    lowlatency: bool = False
    qos: bool = False
    tls: TlsSettings = TlsSettings()


_LOOPBACK_HOSTS = ("127.", "localhost", "[::1]", "::1")


def is_loopback(endpoint: str) -> bool:
    """Whether an endpoint (``tcp/127.0.0.1:7447``) is on this machine's loopback."""
    address = endpoint.partition("/")[2]
    return address.startswith(_LOOPBACK_HOSTS)


def resolved_mode(settings: BusSettings) -> str:
    """``auto``: a peer when every endpoint it connects to is on loopback (the router is on this
    machine: peers then talk directly, the fastest), else a client (everything goes through the
    remote router: one port to open, and the router's access control sees every message).
    With TLS always a client: peers' direct links would pass around the router's access control."""
    if settings.mode != "auto":
        return settings.mode
    if settings.tls.enabled:
        return "client"
    return "peer" if all(is_loopback(e) for e in settings.connect) else "client"


def zenoh_config(settings: BusSettings) -> zenoh.Config:
    """The Zenoh config for ``settings``: explicit endpoints, multicast scouting off unless asked;
    with ``settings.tls``, mutual TLS and nothing else (``SecurityConfigError`` names a bad field)."""
    config = zenoh.Config()
    mode = resolved_mode(settings)
    tls_files = settings.tls.files()
    if tls_files is not None:
        if mode == "peer":
            raise SecurityConfigError(
                "bus.mode: a peer with bus.tls set would take links the router's access control does not"
                " see; use 'client' or 'auto'"
            )
        require_tls_endpoints("bus.listen", settings.listen)
        require_tls_endpoints("bus.connect", settings.connect)
        insert_entries(config, tls_config(tls_files))
    config.insert_json5("mode", json.dumps(mode))
    if settings.listen:
        config.insert_json5("listen/endpoints", json.dumps(list(settings.listen)))
    elif mode == "peer":
        # a peer listens on loopback only unless told otherwise: nothing is opened to the network by default
        config.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    if settings.connect:
        config.insert_json5("connect/endpoints", json.dumps(list(settings.connect)))
        # after a loss the first retry comes connect_retry_ms later, then at most every 2 x that: a client
        # is back about 0.2 s after its router returns (zenoh's default, 1 s growing to 4 s: about 2 s)
        retry = settings.connect_retry_ms
        config.insert_json5(
            "connect/retry",
            json.dumps({"period_init_ms": retry, "period_max_ms": 2 * retry, "period_increase_factor": 1.5}),
        )
    config.insert_json5("transport/link/rx/max_message_size", json.dumps(MAX_MESSAGE))
    # a link whose process dies is seen at once (its socket closes); one that goes silent (a cut
    # network, a hung process) only when this lease, announced to every neighbour, runs out
    config.insert_json5("transport/link/tx/lease", json.dumps(settings.lease_ms))
    if settings.lowlatency and tls_files is None:
        # no batching and no priority queues: a message goes out at once (10-15% off a step here);
        # both ends of a link must agree, so every manami process sets it from [bus]. Not over TLS:
        # zenoh 1.10 then panics closing a link ("handle should be set", zenoh-link-commons tls.rs)
        config.insert_json5("transport/unicast/lowlatency", "true")
    if not settings.qos or (settings.lowlatency and tls_files is None):
        # one queue a link instead of one a priority: every manami message has the same priority, and
        # the queues cost each message CPU on both ends (about 15% of a step here); the two ends of a
        # link agree on it by themselves, so a router with QoS on is fine
        config.insert_json5("transport/unicast/qos/enabled", "false")
    config.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast_scouting))
    config.insert_json5("scouting/gossip/enabled", json.dumps(settings.gossip))
    if settings.gossip:
        # peers that meet through a router dial each other; "greater-zid" makes one side dial, so the mesh forms
        config.insert_json5(
            "scouting/gossip/autoconnect_strategy",
            json.dumps({"peer": {"to_router": "always", "to_peer": "greater-zid"}}),
        )
    return config


def open_session(settings: BusSettings, extra: Mapping[str, Any] | None = None) -> zenoh.Session:
    """A session for ``settings``; ``extra`` config entries on top (the router's access control)."""
    return zenoh.open(insert_entries(zenoh_config(settings), extra or {}))


class Counters:
    """What a service received and dropped, per key; thread-safe; logs bad payloads rate-limited."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.received: dict[str, int] = {}
        self.dropped: dict[str, int] = {}
        self.stale = 0
        self._warned_at: dict[str, float] = {}
        self._unwarned: dict[str, int] = {}

    def receive(self, key: str) -> None:
        with self._lock:
            self.received[key] = self.received.get(key, 0) + 1

    def count_stale(self) -> None:
        with self._lock:
            self.stale += 1

    def drop(self, key: str, reason: str) -> None:
        now = time.monotonic()
        with self._lock:
            self.dropped[key] = self.dropped.get(key, 0) + 1
            last = self._warned_at.get(key)
            if last is not None and now - last < WARN_INTERVAL:
                self._unwarned[key] = self._unwarned.get(key, 0) + 1
                return
            self._warned_at[key] = now
            also = self._unwarned.pop(key, 0)
        more = f" (and {also} more since the last warning)" if also else ""
        log.warning("dropped a bad payload on %s: %s%s", key, reason, more)

    def snapshot(self) -> tuple[dict[str, int], dict[str, int], int]:
        with self._lock:
            return dict(self.received), dict(self.dropped), self.stale

    def forget(self, prefix: str) -> None:
        """Drop the counts of every key under ``prefix`` (a robot no longer served)."""
        with self._lock:
            for table in (self.received, self.dropped, self._warned_at, self._unwarned):
                for key in [k for k in table if k.startswith(prefix)]:
                    del table[key]


def matched(publisher: zenoh.Publisher) -> bool:
    """Whether a subscriber matches ``publisher`` now."""
    # zenoh's stub types matching_status as bool; it is a MatchingStatus, always true: its field tells
    status: Any = publisher.matching_status
    return bool(status.matching)


def wait_matched(publisher: zenoh.Publisher, timeout: float, stop: threading.Event | None = None) -> bool:
    """Wait up to ``timeout`` s (or until ``stop`` is set) for a subscriber to match ``publisher``.

    A client's put goes no further than its router when the router has not yet told it of a subscriber:
    the first messages on a new publisher are lost without this wait."""
    deadline = time.monotonic() + timeout
    while not matched(publisher):
        if time.monotonic() >= deadline or (stop is not None and stop.is_set()):
            return False
        time.sleep(0.01)
    return True


class TypedPublisher:
    """Publishes messages on one key; BLOCK congestion control (DROP loses messages at full rate)."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.key = key
        self._publisher = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)

    def put(self, message: Any) -> None:
        self._publisher.put(encode(message))

    @property
    def matched(self) -> bool:
        return matched(self._publisher)

    def undeclare(self) -> None:
        self._publisher.undeclare()


def subscribe(
    session: zenoh.Session,
    key: str,
    kind: Any,
    on_message: Callable[[Any], None],
    counters: Counters,
    robot: str | None = None,
) -> zenoh.Subscriber[None]:
    """Deliver each valid ``kind`` message on ``key`` to ``on_message``; drop and count the rest.

    ``robot``: a message whose robot id differs from the key's is dropped too. ``on_message`` may
    raise ``queue.Full`` (a bounded inbox's ``put_nowait``): the message is then dropped and counted,
    so a flood cannot grow a service's memory without bound.
    """

    def callback(sample: zenoh.Sample) -> None:
        where = str(sample.key_expr)
        try:
            size = len(sample.payload)
            if size > MAX_PAYLOAD:  # refused before it is even copied out of Zenoh
                raise BadPayload(f"payload of {size} bytes is over the {MAX_PAYLOAD}-byte limit")
            message = decode_checked(sample.payload.to_bytes(), kind)
            if robot is not None and getattr(message, "robot", robot) != robot:
                raise BadPayload(f"robot {message.robot!r} does not match the key's robot {robot!r}")
        except BadPayload as exc:
            counters.drop(where, str(exc))
            return
        try:
            on_message(message)
        except BadPayload as exc:  # valid, but not one the handler can use (sound that is not 16-bit samples)
            counters.drop(where, str(exc))
            return
        except queue.Full:
            counters.drop(where, "the service's inbox is full (a flood): message dropped")
            return
        except zenoh.ZError:
            if session.is_closed():  # the service is ending: a reply it can no longer send is no fault
                log.debug("dropped a reply on %s: the session closed while it was handled", where)
                return
            log.exception("handling a message on %s failed", where)
        except Exception:  # a bug in a handler must not kill Zenoh's thread
            log.exception("handling a message on %s failed", where)
        counters.receive(where)

    return session.declare_subscriber(key, zenoh.handlers.Callback(callback, indirect=False))


class AliveServices:
    """The services whose liveliness tokens are up, kept current by a liveliness subscriber."""

    def __init__(
        self, session: zenoh.Session, robot: str, on_change: Callable[[str, bool], None] | None = None
    ) -> None:
        self._lock = threading.Lock()
        self._alive: set[str] = set()
        self._on_change = on_change

        def callback(sample: zenoh.Sample) -> None:
            service = keys.service_of_key(str(sample.key_expr))
            up = sample.kind == zenoh.SampleKind.PUT
            with self._lock:
                (self._alive.add if up else self._alive.discard)(service)
            if self._on_change is not None:
                try:
                    self._on_change(service, up)
                except Exception:
                    log.exception("liveliness handler failed for %s", service)

        self._subscriber = session.liveliness().declare_subscriber(
            keys.alive_any(robot), zenoh.handlers.Callback(callback, indirect=False), history=True
        )

    def __contains__(self, service: object) -> bool:
        with self._lock:
            return service in self._alive

    def current(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._alive)

    def wait_for(self, services: Iterable[str], timeout: float, stop: threading.Event | None = None) -> frozenset[str]:
        """Wait until all ``services`` are alive, ``timeout`` passes or ``stop`` is set; the ones still missing."""
        wanted = set(services)
        deadline = time.monotonic() + timeout
        stop = stop or threading.Event()
        while True:
            missing = frozenset(wanted - self.current())
            if not missing or time.monotonic() >= deadline or stop.wait(0.01):
                return missing


def declare_alive(session: zenoh.Session, robot: str, service: str) -> zenoh.LivelinessToken:
    return session.liveliness().declare_token(keys.alive(robot, service))


def fetch(session: zenoh.Session, key: str, kind: Any, parameters: str, timeout: float, counters: Counters) -> Any:
    """The first valid ``kind`` reply to a get on ``key?parameters`` within ``timeout`` s, else ``None``."""
    for reply in session.get(f"{key}?{parameters}", timeout=max(timeout, 0.001)):
        sample = reply.ok
        if sample is None:
            continue
        try:
            return decode_checked(sample.payload.to_bytes(), kind)
        except BadPayload as exc:
            counters.drop(str(sample.key_expr), str(exc))
    return None
