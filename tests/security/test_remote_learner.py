"""The robot's router over mutual TLS with the ACL made from the service table: who may connect, command
and report.

Real processes: the router (deploy/zenoh/router-tls.json5, with the ACL ``manami run router`` makes)
and a robot-side subscriber (motion's identity)
(deploy/zenoh/robot-tls.json5) each run in their own process (tests/security/zenoh_node.py); the
learner (deploy/zenoh/pc-tls.json5) and the intruders are sessions in the test process. Every
certificate is made at test time, by `manami certs` and, for the intruders, by the same CA or another.
An absence is only asserted after a later control message on the same path has arrived.
"""

from __future__ import annotations

import itertools
import json
import queue
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
import zenoh

from protocol.tls import CA_FILE, TlsFiles, insert_entries, tls_config, tls_endpoint
from services.certs.acl import access_control
from services.common.identities import LEARNER_COMMON_NAME
from services.common.security import PC_TLS_CONFIG, ROBOT_TLS_CONFIG, ROUTER_TLS_CONFIG, load_config
from tests.security.conftest import ROBOT

if TYPE_CHECKING:
    from tests.security.conftest import Pki  # the pki fixture's type

pytestmark = [pytest.mark.slow, pytest.mark.process]

NODE_SCRIPT = Path(__file__).with_name("zenoh_node.py")
ARRIVAL_DEADLINE = 10.0  # what must arrive arrives in milliseconds here; 10 s is margin, not expectation
ABSENCE_WINDOW = 1.0  # what is denied gets this long to show up anyway, before the control message


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class Node:
    """A ``zenoh_node.py`` process; its JSON-line events are collected by a reader thread."""

    def __init__(
        self,
        config: Path,
        *,
        tls_dir: Path | None,
        entries: dict[str, Any],
        subscribe: str | None = None,
        lifetime: float = 120.0,
    ) -> None:
        command = [sys.executable, str(NODE_SCRIPT), str(config), "--lifetime", str(lifetime)]
        if tls_dir is not None:
            command += ["--tls-dir", str(tls_dir)]
        for key, value in entries.items():
            command += ["--set", f"{key}={json.dumps(value)}"]
        if subscribe:
            command += ["--subscribe", subscribe]
        self.process = subprocess.Popen(
            command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self.samples: list[dict[str, Any]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        started = self._next_event(lambda e: e["event"] in ("ready", "error"), ARRIVAL_DEADLINE)
        if started["event"] != "ready":
            self.close()
            raise RuntimeError(f"zenoh node {config.name} did not start: {started} {self.stderr()}")

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            event = json.loads(line)
            if event["event"] == "sample":
                self.samples.append(event)
            self.events.put(event)
        self.events.put({"event": "exit"})

    def _next_event(self, wanted: Callable[[dict[str, Any]], bool], timeout: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                event = self.events.get(timeout=left)
            except queue.Empty:
                break
            if wanted(event) or event["event"] == "exit":
                return event
        raise TimeoutError(f"no matching event within {timeout} s")

    def wait_sample(self, payload: str, timeout: float = ARRIVAL_DEADLINE) -> dict[str, Any]:
        event = self._next_event(lambda e: e["event"] == "sample" and e["payload"] == payload, timeout)
        if event["event"] == "exit":
            raise RuntimeError(f"the node exited before {payload!r} arrived: {self.stderr()}")
        return event

    def received(self, payload: str, timeout: float) -> bool:
        try:
            self.wait_sample(payload, timeout)
        except TimeoutError:
            return False
        return True

    def payloads(self) -> list[str]:
        return [sample["payload"] for sample in list(self.samples)]

    def stderr(self) -> str:
        if self.process.stderr is None or self.process.poll() is None:
            return ""
        return self.process.stderr.read()

    def close(self) -> int:
        """Close stdin (the node ends by itself); kill only our own process if it overstays."""
        if self.process.stdin and not self.process.stdin.closed:
            self.process.stdin.close()
        try:
            return self.process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.process.kill()
            return self.process.wait(timeout=5)
        finally:
            self._reader.join(timeout=5)
            for stream in (self.process.stdout, self.process.stderr):
                if stream:
                    stream.close()


class Collector:
    """An in-process subscriber's samples, with a wait for a given payload."""

    def __init__(self) -> None:
        self.payloads: list[str] = []
        self.keys: list[str] = []
        self.kinds: list[str] = []
        self._changed = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._changed:
            self.payloads.append(sample.payload.to_bytes().decode("utf-8", "replace"))
            self.keys.append(str(sample.key_expr))
            self.kinds.append(str(sample.kind))
            self._changed.notify_all()

    def wait_for(self, predicate: Callable[[Collector], bool], timeout: float = ARRIVAL_DEADLINE) -> bool:
        with self._changed:
            return self._changed.wait_for(lambda: predicate(self), timeout)

    def received(self, payload: str, timeout: float = ARRIVAL_DEADLINE) -> bool:
        return self.wait_for(lambda c: payload in c.payloads, timeout)


def client_config(deployed: Path, endpoint: str, tls_dir: Path | None) -> zenoh.Config:
    """A deployed client config, pointed at ``endpoint``, with the identity in ``tls_dir``."""
    config = load_config(deployed)
    insert_entries(config, {"connect/endpoints": [endpoint]})
    if tls_dir is not None:
        insert_entries(config, tls_config(TlsFiles.from_dir(tls_dir)))
    return config


@dataclass
class RobotRouter:
    port: int
    node: Node

    def endpoint(self, host: str = "localhost") -> str:
        return tls_endpoint(host, self.port)


def start_router(tls_dir: Path, **extra_entries: Any) -> RobotRouter:
    """The deployed router config with the ACL of the robot ``ROBOT``, listening on a fresh loopback port."""
    port = free_port()
    entries = {
        "listen/endpoints": [tls_endpoint("127.0.0.1", port)],
        "access_control": access_control([ROBOT], [LEARNER_COMMON_NAME]),
        **extra_entries,
    }
    return RobotRouter(port, Node(ROUTER_TLS_CONFIG, tls_dir=tls_dir, entries=entries))


def start_robot_subscriber(tls_dir: Path, router: RobotRouter) -> Node:
    """A robot-side process (deployed robot config) listening for the learner's action commands."""
    return Node(
        ROBOT_TLS_CONFIG,
        tls_dir=tls_dir,
        entries={"connect/endpoints": [router.endpoint()]},
        subscribe=f"manami/{ROBOT}/learner/action",
    )


@pytest.fixture(scope="module")
def router(pki: Pki) -> Iterator[RobotRouter]:
    robot_router = start_router(pki.service("router"))
    yield robot_router
    assert robot_router.node.close() == 0


@pytest.fixture(scope="module")
def robot_subscriber(pki: Pki, router: RobotRouter) -> Iterator[Node]:
    node = start_robot_subscriber(pki.service("motion"), router)
    yield node
    assert node.close() == 0


@pytest.fixture
def open_session() -> Iterator[Callable[..., zenoh.Session]]:
    """Open in-process client sessions from a deployed config; all are closed at the end of the test."""
    sessions: list[zenoh.Session] = []

    def opener(tls_dir: Path | None, endpoint: str, deployed: Path = PC_TLS_CONFIG) -> zenoh.Session:
        session = zenoh.open(client_config(deployed, endpoint, tls_dir))
        sessions.append(session)
        return session

    yield opener
    for session in sessions:
        session.close()


ACTION = f"manami/{ROBOT}/learner/action"
TALK = f"manami/{ROBOT}/audio/talk"
_serial = itertools.count()


def unique(label: str) -> str:
    return f"{label}-{next(_serial)}-{time.monotonic_ns()}"


def put_until_received(session: zenoh.Session, key: str, received: Callable[[str, float], bool], label: str) -> str:
    """Put fresh payloads until one arrives: the route from ``session`` to the subscriber is up."""
    deadline = time.monotonic() + ARRIVAL_DEADLINE
    while time.monotonic() < deadline:
        payload = unique(label)
        session.put(key, payload)
        if received(payload, 0.2):
            return payload
    raise AssertionError(f"nothing put on {key} arrived within {ARRIVAL_DEADLINE} s")


@pytest.mark.process
def test_learner_commands_reach_the_robot(pki: Pki, router: RobotRouter, robot_subscriber: Node, open_session):
    learner = open_session(pki.learner, router.endpoint())
    put_until_received(learner, ACTION, robot_subscriber.received, "warm-up")
    command = unique("wave")
    learner.put(ACTION, command)
    sample = robot_subscriber.wait_sample(command)
    assert (sample["key"], sample["kind"]) == (ACTION, "SampleKind.PUT")


@pytest.mark.process
def test_declared_publishers_deliver_every_message_both_ways(
    pki: Pki, router: RobotRouter, robot_subscriber: Node, open_session
):
    """Services publish through declared publishers (congestion control BLOCK). Under the ACL, a
    publisher only keeps sending if the router may tell it that a subscriber exists (egress
    declare_subscriber): without that rule, zenoh 1.10 delivered the first put and dropped the rest."""
    learner = open_session(pki.learner, router.endpoint())
    readings = Collector()
    learner.declare_subscriber(f"manami/{ROBOT}/range/**", readings)
    robot = open_session(pki.service("range"), router.endpoint(), deployed=ROBOT_TLS_CONFIG)
    put_until_received(learner, ACTION, robot_subscriber.received, "warm-up")
    put_until_received(robot, f"manami/{ROBOT}/range/distance", readings.received, "warm-up")

    block = zenoh.CongestionControl.BLOCK
    commands = [unique("command") for _ in range(50)]
    distances = [unique("distance") for _ in range(50)]
    with (
        learner.declare_publisher(ACTION, congestion_control=block) as command_publisher,
        robot.declare_publisher(f"manami/{ROBOT}/range/distance", congestion_control=block) as range_publisher,
    ):
        for command, distance in zip(commands, distances):
            command_publisher.put(command)
            range_publisher.put(distance)
        robot_subscriber.wait_sample(commands[-1])
        assert readings.received(distances[-1])
    assert [p for p in robot_subscriber.payloads() if p.startswith("command-")] == commands
    assert [p for p in readings.payloads if p.startswith("distance-")] == distances


@pytest.mark.parametrize("identity", ["intruder", "voice"])
@pytest.mark.process
def test_other_identities_cannot_command_the_motors(
    identity: str, pki: Pki, router: RobotRouter, robot_subscriber: Node, open_session
):
    """A valid certificate of the manami CA is not enough, nor a robot service's: only the learner's CN may
    put actions."""
    learner = open_session(pki.learner, router.endpoint())
    put_until_received(learner, ACTION, robot_subscriber.received, "warm-up")
    other = open_session(
        pki.intruder if identity == "intruder" else pki.service(identity), router.endpoint()
    )  # it does connect: TLS accepts it
    forged = [unique(f"forged-by-{identity}") for _ in range(5)]
    for payload in forged:
        other.put(ACTION, payload)
    with other.declare_publisher(ACTION) as publisher:
        publisher.put(forged[0] + "-via-publisher")
    time.sleep(ABSENCE_WINDOW)
    control = unique("control")
    learner.put(ACTION, control)
    robot_subscriber.wait_sample(control)
    assert not [p for p in robot_subscriber.payloads() if p.startswith(f"forged-by-{identity}")]


@pytest.mark.process
def test_without_the_acl_the_intruder_would_get_through(pki: Pki, open_session):
    """The same intruder against a router with access control off: its command does arrive, so the
    absence above is the ACL's doing, not the test's timing."""
    open_router = start_router(pki.service("router"), **{"access_control/enabled": False})
    subscriber = start_robot_subscriber(pki.service("motion"), open_router)
    try:
        intruder = open_session(pki.intruder, open_router.endpoint())
        put_until_received(intruder, ACTION, subscriber.received, "forged-by-intruder")
    finally:
        assert subscriber.close() == 0
        assert open_router.node.close() == 0


@pytest.mark.process
def test_robot_readings_reach_the_learner_and_forged_ones_do_not(pki: Pki, router: RobotRouter, open_session):
    learner = open_session(pki.learner, router.endpoint())
    readings = Collector()
    learner.declare_subscriber(f"manami/{ROBOT}/**", readings)
    robot = open_session(pki.service("audio"), router.endpoint(), deployed=ROBOT_TLS_CONFIG)
    put_until_received(robot, TALK, readings.received, "talk-warm-up")

    forger = open_session(pki.learner, router.endpoint())  # the learner's own identity, another session
    intruder = open_session(pki.intruder, router.endpoint())
    for key in (TALK, f"manami/{ROBOT}/range/distance", f"manami/{ROBOT}/motion/done"):
        forger.put(key, unique("forged-by-learner"))
        intruder.put(key, unique("forged-by-intruder"))
    time.sleep(ABSENCE_WINDOW)
    reading = unique("talk-9s")
    robot.put(TALK, reading)
    assert readings.received(reading)
    assert not [p for p in readings.payloads if p.startswith("forged-by")]


@pytest.mark.process
def test_an_intruder_cannot_listen_in(pki: Pki, router: RobotRouter, robot_subscriber: Node, open_session):
    eavesdropper = Collector()
    intruder = open_session(pki.intruder, router.endpoint())
    intruder.declare_subscriber("manami/**", eavesdropper)
    learner = open_session(pki.learner, router.endpoint())
    put_until_received(learner, ACTION, robot_subscriber.received, "secret-warm-up")
    time.sleep(ABSENCE_WINDOW)
    secret = unique("secret")
    learner.put(ACTION, secret)
    robot_subscriber.wait_sample(secret)
    assert eavesdropper.payloads == []


@pytest.mark.process
def test_liveliness_crosses_for_members_only(pki: Pki, router: RobotRouter, open_session):
    """The robot sees the learner appear and vanish (how motion knows it lost the learner); a token an
    intruder or the learner declares under a robot service's prefix is not seen."""
    robot = open_session(pki.service("motion"), router.endpoint(), deployed=ROBOT_TLS_CONFIG)
    alive = Collector()
    robot.liveliness().declare_subscriber(f"manami/{ROBOT}/*/alive", alive, history=True)
    intruder = open_session(pki.intruder, router.endpoint())
    intruder.liveliness().declare_token(f"manami/{ROBOT}/learner/alive")
    learner = open_session(pki.learner, router.endpoint())
    forged = learner.liveliness().declare_token(f"manami/{ROBOT}/motion/alive")
    token = learner.liveliness().declare_token(f"manami/{ROBOT}/learner/alive")
    assert alive.wait_for(lambda c: c.kinds.count("SampleKind.PUT") >= 1)
    token.undeclare()
    assert alive.wait_for(lambda c: "SampleKind.DELETE" in c.kinds)
    forged.undeclare()
    time.sleep(ABSENCE_WINDOW)
    assert alive.keys == [f"manami/{ROBOT}/learner/alive"] * 2
    assert alive.kinds == ["SampleKind.PUT", "SampleKind.DELETE"]


def _open_fails(config: zenoh.Config) -> str:
    started = time.monotonic()
    with pytest.raises(zenoh.ZError) as refused:
        zenoh.open(config).close()
    assert time.monotonic() - started < ARRIVAL_DEADLINE  # refused at once, not after a hang
    return str(refused.value)


@pytest.mark.process
def test_a_client_without_a_certificate_cannot_connect(pki: Pki, router: RobotRouter):
    """It trusts the robot's CA but has no certificate of its own (and does not ask for mTLS itself, so
    nothing on its side stops it): the router ends the handshake, and zenoh.open raises ZError at once
    (a client does not get a session that silently carries nothing). With the router's mTLS off the
    same client connects, which is how this test was checked."""
    config = zenoh.Config()
    insert_entries(
        config,
        {
            "mode": "client",
            "connect/endpoints": [router.endpoint()],
            "scouting/multicast/enabled": False,
            "transport/link/tls/root_ca_certificate": str(pki.learner / CA_FILE),
        },
    )
    assert "Unable to connect" in _open_fails(config)


@pytest.mark.process
def test_plain_tcp_cannot_connect(router: RobotRouter):
    config = zenoh.Config()
    insert_entries(
        config,
        {
            "mode": "client",
            "connect/endpoints": [f"tcp/127.0.0.1:{router.port}"],
            "scouting/multicast/enabled": False,
        },
    )
    _open_fails(config)


def test_a_certificate_of_another_ca_is_refused(pki: Pki, router: RobotRouter):
    """It even claims the learner's CN; the router does not trust its issuer."""
    _open_fails(client_config(PC_TLS_CONFIG, router.endpoint(), pki.foreign))


def test_an_expired_learner_certificate_is_refused(pki: Pki, router: RobotRouter):
    _open_fails(client_config(PC_TLS_CONFIG, router.endpoint(), pki.expired_learner))


@pytest.mark.parametrize("host", ["localhost", "127.0.0.1"])
def test_the_learner_checks_the_robot_name(host: str, pki: Pki, router: RobotRouter, open_session):
    """The robot's certificate names loopback; the learner dialling either name is accepted."""
    learner = open_session(pki.learner, router.endpoint(host))
    assert str(learner.info.zid())
    assert list(learner.info.routers_zid())


@pytest.mark.process
def test_a_robot_certificate_for_another_host_is_refused(pki: Pki):
    """Right CA, right CN, but it names elsewhere.test: the PC will not take it for localhost."""
    impostor = start_router(pki.misnamed_router)
    try:
        _open_fails(client_config(PC_TLS_CONFIG, impostor.endpoint("localhost"), pki.learner))
    finally:
        assert impostor.node.close() == 0
