"""The certificates every security test uses, made once per test session (by ``manami certs``, and
for the identities it does not make, by the same CA or another)."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from protocol.tls import CA_FILE, CERT_FILE, KEY_FILE
from services.certs.authority import Authority
from services.common.identities import LEARNER_COMMON_NAME, LOOPBACK_NAMES, ROUTER_COMMON_NAME, ROUTER_ROLE
from services.cli import main as manami


#: the robot id the services' certificates name (a TLS test's ``TestRobot(..., robot=ROBOT)``)
ROBOT = "tls-robot"


@dataclass(frozen=True)
class Pki:
    """One CA made by ``manami certs`` and every identity the tests need, each a folder of 3 files."""

    robot: Path  # robot/: one identity per service of robot ``ROBOT``, robot/<service>/ (router/ included)
    learner: Path
    intruder: Path  # same CA, CN "intruder"
    foreign: Path  # another CA, claiming the learner's CN; trusts the real CA for the router
    misnamed_router: Path  # the router's CN from the real CA, but naming another host
    expired_learner: Path  # the learner's CN from the real CA, valid until yesterday

    def service(self, name: str) -> Path:
        """The identity of the robot's service ``name`` (``router`` too)."""
        return self.robot / name


def _write_identity(folder: Path, ca_pem: bytes, certificate_pem: bytes, key_pem: bytes) -> Path:
    folder.mkdir(mode=0o700)
    (folder / CA_FILE).write_bytes(ca_pem)
    (folder / CERT_FILE).write_bytes(certificate_pem)
    key = folder / KEY_FILE
    key.touch(mode=0o600)
    key.write_bytes(key_pem)
    return folder


def _expired(ca: Authority, common_name: str) -> tuple[bytes, bytes]:
    """A certificate of ``ca`` that expired yesterday (manami certs makes none such, so it is built here)."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = dt.datetime.now(dt.UTC)
    certificate = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)]))
        .issuer_name(ca.certificate.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(days=10))
        .not_valid_after(now - dt.timedelta(days=1))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        .sign(ca.key, hashes.SHA256())
    )
    key_pem = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    return certificate.public_bytes(serialization.Encoding.PEM), key_pem


@pytest.fixture(scope="session")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    out = tmp_path_factory.mktemp("pki")
    made = ["certs", "--out", str(out / "made"), "--robot", "robot.test", "--robot-id", ROBOT, "--days", "2"]
    assert manami(made) == 0
    ca_pem = (out / "made" / "ca" / CA_FILE).read_bytes()
    ca = Authority.from_pem(ca_pem, (out / "made" / "ca" / "ca-key.pem").read_bytes())
    intruder = ca.issue("intruder", ["intruder.test"], days=2)
    misnamed = ca.issue(ROUTER_COMMON_NAME, ["elsewhere.test"], days=2, role=ROUTER_ROLE)
    foreign = Authority.create(days=2).issue("manami-learner", list(LOOPBACK_NAMES), days=2)
    expired = _expired(ca, LEARNER_COMMON_NAME)
    return Pki(
        robot=out / "made" / "robot",
        learner=out / "made" / "pc",
        intruder=_write_identity(out / "intruder", ca_pem, intruder.certificate_pem, intruder.key_pem),
        foreign=_write_identity(out / "foreign", ca_pem, foreign.certificate_pem, foreign.key_pem),
        misnamed_router=_write_identity(out / "misnamed", ca_pem, misnamed.certificate_pem, misnamed.key_pem),
        expired_learner=_write_identity(out / "expired", ca_pem, *expired),
    )
