"""A fleet's identities (``manami certs --robots``) and the router's access control made from them.

Real processes: ``manami run router`` with the generated ACL over mutual TLS; the robots and the
learner host are sessions in the test process, each with its own certificate. An absence is only
asserted after a later message on the same key, from an identity allowed to send it, has arrived.
"""

from __future__ import annotations

import queue
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import NameOID

from protocol import keys, services
from protocol.bus import BusSettings, open_session, wait_matched
from protocol.codec import encode
from protocol.messages import ControlCommand
from protocol.tls import SecurityConfigError, TlsSettings
from services.common.certificates import role_of
from services.common.identities import LEARNER_ROLE, ROBOT_ROLE, ROUTER_COMMON_NAME, ROUTER_ROLE
from services.certs.acl import ROBOT_IDENTITIES, access_control
from services.common.security import access_control_config, check_identity
from services.testing import ROOT
from services.up.processes import ServiceProcess, free_port, service_argv, wait_for_port

pytestmark = pytest.mark.process

ROBOTS = ("r1", "r2", "r3")
LEARNERS = ("hostA", "hostB")
ARRIVAL_DEADLINE = 10.0  # arrivals take milliseconds here; this is margin


def manami_certs(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", "certs", *args], capture_output=True, text=True, timeout=60, cwd=ROOT
    )


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fleet") / "out"
    done = manami_certs(
        "--out", str(out), "--robots", ",".join(ROBOTS), "--learners", ",".join(LEARNERS), "--days", "2"
    )
    assert done.returncode == 0, done.stderr
    return out


def subject(path: Path) -> tuple[str, str]:
    name = x509.load_pem_x509_certificate(path.read_bytes()).subject
    return (
        name.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value,
        name.get_attributes_for_oid(NameOID.ORGANIZATIONAL_UNIT_NAME)[0].value,
    )  # type: ignore[return-value]


@pytest.mark.process
def test_each_robot_and_learner_host_has_its_own_identity(fleet: Path):
    ca = x509.load_pem_x509_certificate((fleet / "ca" / "ca.pem").read_bytes())
    expected = {
        **{f"robots/{r}/{s.name}": (f"{s.name}.{r}", ROBOT_ROLE) for r in ROBOTS for s in ROBOT_IDENTITIES},
        **{f"learners/{h}": (h, LEARNER_ROLE) for h in LEARNERS},
        "router": (ROUTER_COMMON_NAME, ROUTER_ROLE),
    }
    for folder, identity in expected.items():
        cert = fleet / folder / "cert.pem"
        assert subject(cert) == identity
        x509.load_pem_x509_certificate(cert.read_bytes()).verify_directly_issued_by(ca)
        assert stat.S_IMODE((fleet / folder / "key.pem").stat().st_mode) == 0o600
        assert role_of(cert.read_bytes()) == identity[1]
    assert not (fleet / "robot").exists() and not (fleet / "pc").exists()


@pytest.mark.process
def test_the_generated_acl_is_the_one_made_from_the_names(fleet: Path):
    loaded = access_control_config(fleet / "router" / "access-control.json5")  # zenoh fills in unset fields
    acl = {
        section: [{k: v for k, v in item.items() if v is not None} for item in items]
        if isinstance(items, list)
        else items
        for section, items in loaded.items()
    }
    assert acl == access_control(ROBOTS, LEARNERS, relay=True)
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {
        **{f"{s.name}.{r}": [f"{s.name}.{r}"] for r in ROBOTS for s in ROBOT_IDENTITIES},
        "hostA": ["hostA"],
        "hostB": ["hostB"],
        "routers": [ROUTER_COMMON_NAME],
    }
    policies = {p["id"]: p for p in acl["policies"]}
    assert policies["routers"]["rules"] == ["routers-relay"]
    # each identity its own policy, of its own rules; all of a robot's under its own prefix
    assert all(p["subjects"] == [p["id"]] for p in policies.values())
    rules = {rule["id"]: rule for rule in acl["rules"]}
    assert {
        e
        for r in policies["audio.r3"]["rules"]
        if rules[r]["messages"] != ["declare_subscriber"] or rules[r]["flows"] != ["egress"]  # who listens
        for e in rules[r]["key_exprs"]
        if not e.startswith("manami/r3/")
    } == set()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--robots", "r1,r1"], "'r1' is named twice"),
        (["--robots", "r1", "--learners", "r1"], "'r1' is named as a robot and as a learner host"),
        (["--robots", "r/1"], "robot name 'r/1': use 1-64 letters"),
        (["--robots", ROUTER_COMMON_NAME], "is the routers' identity"),
        (["--learners", "hostA"], "--learners: only with --robots"),
    ],
)
@pytest.mark.process
def test_bad_fleets_are_refused_by_name(tmp_path: Path, args: list[str], message: str):
    refused = manami_certs("--out", str(tmp_path / "out"), *args)
    assert refused.returncode == 2 and message in refused.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("service", "robot", "folder", "message"),
    [
        ("learner", "r1", "robots/r1/audio", "is the identity of robot 'audio.r1', but this is the learner"),
        ("audio", "r1", "learners/hostA", "is the identity of learner 'hostA', but this is the audio"),
        ("motion", "r1", "robots/r2/motion", "is the identity 'motion.r2', but this is the motion of robot 'r1'"),
        ("voice", "r1", "robots/r1/motion", "is the identity 'motion.r1', but this is the voice of robot 'r1'"),
        ("participant", "r1", "router", "is the identity of router 'manami-router'"),
    ],
)
def test_an_identity_of_another_role_or_robot_is_refused(
    fleet: Path, service: str, robot: str, folder: str, message: str
):
    with pytest.raises(SecurityConfigError, match=message):
        check_identity(service, robot, TlsSettings(dir=str(fleet / folder)))


@pytest.mark.parametrize(
    ("service", "folder"), [("learner", "learners/hostB"), ("range", "robots/r1/range"), ("router", "router")]
)
def test_the_right_identity_is_taken(fleet: Path, service: str, folder: str):
    check_identity(service, "r1", TlsSettings(dir=str(fleet / folder)))


@pytest.mark.process
def test_a_learner_given_a_robots_identity_does_not_start(fleet: Path, tmp_path: Path):
    port = free_port()
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "run",
            "learner",
            "--connect",
            f"tls/127.0.0.1:{port}",
            "--set",
            "robot=r1",
            "--set",
            f"bus.tls.dir={fleet / 'robots' / 'r1' / 'audio'}",
            "--set",
            f"learner.data={tmp_path / 'data'}",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert done.returncode == 78  # EX_CONFIG: no launcher starts it again, a retry cannot fix it
    assert (
        "needs a learner's identity" in done.stderr
        and str(fleet / "robots" / "r1" / "audio" / "cert.pem") in done.stderr
    )


class Member:
    """One identity's session on the fleet's router, collecting what arrives on the keys it watches."""

    def __init__(self, endpoint: str, folder: Path) -> None:
        self.session = open_session(BusSettings(mode="client", connect=(endpoint,), tls=TlsSettings(dir=str(folder))))
        self.arrived: queue.Queue[tuple[str, bytes]] = queue.Queue()
        self._subscribers: list[zenoh.Subscriber] = []

    def watch(self, key: str) -> None:
        self._subscribers.append(
            self.session.declare_subscriber(
                key,
                zenoh.handlers.Callback(
                    lambda sample: self.arrived.put((str(sample.key_expr), sample.payload.to_bytes())), indirect=False
                ),
            )
        )

    def publisher(self, key: str) -> zenoh.Publisher:
        return self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)

    def close(self) -> None:
        self.session.close()

    def got(self, payload: bytes, timeout: float) -> bool:
        """Whether ``payload`` arrives within ``timeout`` (what arrived before it is dropped)."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                if self.arrived.get(timeout=left)[1] == payload:
                    return True
            except queue.Empty:
                break
        return False

    def until(self, payload: bytes) -> list[bytes]:
        """Everything that arrived up to and including ``payload``."""
        seen: list[bytes] = []
        deadline = time.monotonic() + ARRIVAL_DEADLINE
        while (left := deadline - time.monotonic()) > 0:
            try:
                _, data = self.arrived.get(timeout=left)
            except queue.Empty:
                break
            seen.append(data)
            if data == payload:
                return seen
        raise AssertionError(f"{payload!r} never arrived; got {seen}")


@pytest.fixture(scope="module")
def fleet_router(fleet: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = ServiceProcess(
        "router",
        service_argv(
            "router",
            None,
            {
                "bus.listen": [endpoint],
                "bus.tls.dir": str(fleet / "router"),
                "router.access_control": str(fleet / "router" / "access-control.json5"),
            },
        ),
        log_path=tmp_path_factory.mktemp("fleet-router") / "router.log",
        cwd=ROOT,
    )
    try:
        wait_for_port(endpoint, 20)
        yield endpoint
    finally:
        router.stop(timeout=5)


def stop(robot: str, number: int, source: str) -> bytes:
    return encode(ControlCommand(robot=robot, command="stop", step=number, source=source))


@dataclass(frozen=True)
class Route:
    """``sender`` puts on ``key`` (of robot r1) and ``hearer`` hears it; ``forger``'s puts on it reach no
    one, and ``denied`` subscribing to it gets nothing. Identities are folders of the fleet."""

    key: str
    sender: str
    hearer: str
    forger: str | None = None
    denied: str | None = None


ROUTES = {
    # Stop, pause and rest: from the console (the web service) and from the learner host, to whoever acts
    "stop from the console": Route(
        keys.control("r1"), "robots/r1/web", "robots/r1/motion", forger="robots/r1/voice", denied="robots/r2/motion"
    ),
    "stop from the learner host": Route(
        keys.control("r1"), "learners/hostA", "robots/r1/voice", forger="robots/r2/web", denied="robots/r1/participant"
    ),
    "an action command": Route(
        keys.action("r1"), "learners/hostB", "robots/r1/motion", forger="robots/r1/voice", denied="robots/r2/motion"
    ),
    # a child's camera frames: to the services whose row subscribes to them, not the voice nor the PC
    "frames, not to the voice": Route(
        keys.web("r1", "frame"), "robots/r1/web", "robots/r1/vision", forger="robots/r1/range", denied="robots/r1/voice"
    ),
    "frames, not to the PC": Route(
        keys.web("r1", "frame"), "robots/r1/web", "robots/r1/range", denied="learners/hostA"
    ),
    "a reading": Route(
        keys.reading("r1", "talk"), "robots/r1/audio", "learners/hostA", forger="robots/r2/audio",
        denied="robots/r1/voice",
    ),
    "a step record stays with its robot": Route(
        keys.step("r1"), "learners/hostA", "robots/r1/web", forger="robots/r1/motion", denied="robots/r2/web"
    ),
    "the learner's tables, to its robot's console": Route(
        keys.tables("r1"), "learners/hostA", "robots/r1/web", forger="robots/r1/motion", denied="robots/r2/web"
    ),
}  # fmt: skip


def barrier(folder: str, member: Member, witness: Member) -> None:
    """Return once the router has handled all ``member`` sent so far (its puts, its subscriptions): a
    put of its own row's, sent after them on the same link, has reached ``witness`` (a learner host)."""
    if folder.startswith("learners/"):
        key = keys.action("r1")
    else:
        _, robot, name = folder.split("/")
        (first, *_) = [f for f in services.service(name).publishes if f.message not in services.RAW_MEDIA]
        key = keys.at(robot, first.key)
    deadline = time.monotonic() + ARRIVAL_DEADLINE
    while time.monotonic() < deadline:  # again while the witness's own subscription is on its way
        marker = f"barrier {folder} {time.monotonic_ns()}".encode()
        member.session.put(key, marker)
        if witness.got(marker, timeout=0.2):
            return
    raise AssertionError(f"no put of {folder} on {key} reached the witness")


@pytest.mark.parametrize("route", ROUTES.values(), ids=ROUTES.keys())
@pytest.mark.process
def test_each_identity_sends_and_hears_only_its_rows_keys(fleet: Path, fleet_router: str, route: Route):
    """Over mutual TLS with the ACL generated from the service table, one identity per service of each
    robot: what the table says passes (Stop from the console and the learner host among it); a put the
    forger's row does not have, and a subscription the denied identity's row does not have, pass nothing.

    The forger's puts and the denied identity's subscription are handled by the router before the
    sender's first message (``barrier``), so a forged message let through would reach the hearer first;
    the denied identity is checked once two rounds of the sender's messages have reached the hearer."""
    folders = [route.sender, route.hearer, *(f for f in (route.forger, route.denied) if f)]
    members = {folder: Member(fleet_router, fleet / folder) for folder in dict.fromkeys(folders)}
    witness = Member(fleet_router, fleet / "learners" / "hostB")
    try:
        witness.watch("manami/*/**")
        members[route.hearer].watch(route.key)
        if route.denied:
            members[route.denied].watch(route.key)
            barrier(route.denied, members[route.denied], witness)
        publisher = members[route.sender].publisher(route.key)
        assert wait_matched(publisher, ARRIVAL_DEADLINE), f"{route.sender} was never told that {route.hearer} listens"
        if route.forger:  # plain puts: a declared publisher would not even send without a listener
            for number in range(3):
                members[route.forger].session.put(route.key, b"forged %d" % number)
            barrier(route.forger, members[route.forger], witness)
        source = route.sender.rsplit("/", 1)[-1]
        for first in (0, 3):
            sent = [
                stop("r1", n, source) if route.key == keys.control("r1") else b"real %d" % n
                for n in range(first, first + 3)
            ]
            for payload in sent:
                publisher.put(payload)
            assert members[route.hearer].until(sent[-1]) == sent
        if route.denied:
            assert members[route.denied].arrived.empty(), f"{route.denied} heard {route.key}"
    finally:
        for member in (*members.values(), witness):
            member.close()


def test_manami_up_tls_takes_each_process_identity_from_a_fleet_folder(fleet: Path):
    from services.up.command import tls_identities

    identities = tls_identities(str(fleet), ["router", "audio", "learner"], "r2")
    assert identities == {
        "router": {
            "bus.tls.dir": str(fleet / "router"),
            "router.access_control": str(fleet / "router" / "access-control.json5"),
        },
        "audio": {"bus.tls.dir": str(fleet / "robots" / "r2" / "audio")},
        "learner": {"bus.tls.dir": str(fleet / "learners" / "hostA")},
    }
    with pytest.raises(ValueError, match=r"no identity for robot 'r9' in robots/ \(there are: r1, r2, r3\)"):
        tls_identities(str(fleet), ["audio"], "r9")
