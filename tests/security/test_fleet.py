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
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import NameOID

from protocol import keys
from protocol.bus import BusSettings, open_session
from protocol.tls import SecurityConfigError, TlsSettings
from services.certs.authority import role_of
from services.certs.identities import LEARNER_ROLE, ROBOT_ROLE, ROUTER_COMMON_NAME, ROUTER_ROLE
from services.certs.fleet import ROBOT_PUBLISHERS, fleet_access_control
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
        **{f"robots/{r}": (r, ROBOT_ROLE) for r in ROBOTS},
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
    assert acl == fleet_access_control(ROBOTS, LEARNERS)
    rules = {rule["id"]: rule for rule in acl["rules"]}
    assert rules["robot-r2-publishes"]["key_exprs"] == [f"manami/r2/{p}/**" for p in ROBOT_PUBLISHERS]
    assert rules["learners-publish"]["key_exprs"] == ["manami/*/learner/**", "manami/*/control/**"]
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {
        "robot-r1": ["r1"],
        "robot-r2": ["r2"],
        "robot-r3": ["r3"],
        "learner-hostA": ["hostA"],
        "learner-hostB": ["hostB"],
        "routers": [ROUTER_COMMON_NAME],
    }
    policies = {p["id"]: p for p in acl["policies"]}
    assert policies["learners"]["subjects"] == ["learner-hostA", "learner-hostB"]
    assert policies["robot-r3"]["rules"] == ["robot-r3-publishes", "robot-r3-asks-participant"]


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
        ("learner", "r1", "robots/r1", "is the identity of robot 'r1', but this is the learner"),
        ("audio", "r1", "learners/hostA", "is the identity of learner 'hostA', but this is the audio"),
        ("motion", "r1", "robots/r2", "is the identity of robot 'r2', but this service is robot 'r1'"),
        ("participant", "r1", "router", "is the identity of router 'manami-router'"),
    ],
)
def test_an_identity_of_another_role_or_robot_is_refused(
    fleet: Path, service: str, robot: str, folder: str, message: str
):
    with pytest.raises(SecurityConfigError, match=message):
        check_identity(service, robot, TlsSettings(dir=str(fleet / folder)))


@pytest.mark.parametrize(
    ("service", "folder"), [("learner", "learners/hostB"), ("range", "robots/r1"), ("router", "router")]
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
            f"bus.tls.dir={fleet / 'robots' / 'r1'}",
            "--set",
            f"learner.data={tmp_path / 'data'}",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert done.returncode == 78  # EX_CONFIG: no launcher starts it again, a retry cannot fix it
    assert "needs a learner's identity" in done.stderr and str(fleet / "robots" / "r1" / "cert.pem") in done.stderr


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


@pytest.fixture
def fleet_router(fleet: Path, tmp_path: Path) -> Iterator[str]:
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
        log_path=tmp_path / "router.log",
        cwd=ROOT,
    )
    try:
        wait_for_port(endpoint, 20)
        yield endpoint
    finally:
        router.stop(timeout=5)


@pytest.mark.process
def test_only_a_learner_host_commands_a_robot_and_each_robot_reports_only_as_itself(fleet: Path, fleet_router: str):
    r1, r2, host = (Member(fleet_router, fleet / folder) for folder in ("robots/r1", "robots/r2", "learners/hostA"))
    try:
        r1.watch(keys.action("r1"))
        host.watch(keys.reading("r1", "talk"))
        forged_command, command = r2.publisher(keys.action("r1")), host.publisher(keys.action("r1"))
        forged_reading, reading = r2.publisher(keys.reading("r1", "talk")), r1.publisher(keys.reading("r1", "talk"))
        deadline = time.monotonic() + ARRIVAL_DEADLINE
        while not (command.matching_status.matching and reading.matching_status.matching):
            assert time.monotonic() < deadline, "the subscribers were never matched"
            time.sleep(0.01)
        for number in range(3):
            forged_command.put(f"forged {number}".encode())
            command.put(f"command {number}".encode())
            forged_reading.put(f"forged {number}".encode())
            reading.put(f"reading {number}".encode())
        assert r1.until(b"command 2") == [b"command 0", b"command 1", b"command 2"]
        assert host.until(b"reading 2") == [b"reading 0", b"reading 1", b"reading 2"]
    finally:
        for member in (r1, r2, host):
            member.close()


def test_manami_up_tls_takes_each_process_identity_from_a_fleet_folder(fleet: Path):
    from services.up.command import tls_identities

    identities = tls_identities(str(fleet), ["router", "audio", "learner"], "r2")
    assert identities == {
        "router": {
            "bus.tls.dir": str(fleet / "router"),
            "router.access_control": str(fleet / "router" / "access-control.json5"),
        },
        "audio": {"bus.tls.dir": str(fleet / "robots" / "r2")},
        "learner": {"bus.tls.dir": str(fleet / "learners" / "hostA")},
    }
    with pytest.raises(ValueError, match=r"no identity for robot 'r9' in robots/ \(there are: r1, r2, r3\)"):
        tls_identities(str(fleet), ["audio"], "r9")
