"""``manami certs`` and the security config helpers: what is written, with which rights, and refusals."""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import stat
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.x509.oid import ExtendedKeyUsageOID

from services.certs.authority import Authority
from services.common.certificates import common_name_of
from services.certs.acl import ROBOT_IDENTITIES, access_control
from services.common.identities import LEARNER_COMMON_NAME, ROUTER_COMMON_NAME
from protocol.tls import SecurityConfigError, TlsFiles, TlsSettings, insert_entries, tls_config, tls_endpoint
from services.common.security import (
    PC_TLS_CONFIG,
    ROBOT_TLS_CONFIG,
    ROUTER_TLS_CONFIG,
    access_control_config,
    load_config,
)

#: the folders of the identities: the router's and each robot service's under robot/, the PC's
IDENTITIES = ["robot/router", "robot/audio", "robot/range", "robot/vision", "robot/motion", "robot/voice"]
IDENTITIES += ["robot/participant", "robot/web", "robot/learner", "pc"]
FILES = [
    "ca/ca.pem",
    "ca/ca-key.pem",
    *(f"{side}/{name}" for side in IDENTITIES for name in ("ca.pem", "cert.pem", "key.pem")),
]


def manami_certs(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", "certs", *args], capture_output=True, text=True, timeout=60
    )


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("certs") / "out"
    done = manami_certs(
        "--out",
        str(out),
        "--robot",
        "manami-7.local",
        "--robot",
        "192.168.1.40",
        "--robot",
        "MANAMI-7.local",
        "--pc",
        "lab-pc",
        "--days",
        "30",
    )
    assert done.returncode == 0, done.stderr
    return out


def certificate(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


@pytest.mark.process
def test_every_file_is_written_with_owner_only_keys(made: Path):
    assert sorted(str(p.relative_to(made)) for p in made.rglob("*") if p.is_file()) == sorted(FILES)
    for relative in FILES:
        mode = stat.S_IMODE((made / relative).stat().st_mode)
        assert mode == (0o600 if "key" in relative else 0o644), relative
    for folder in ("ca", "robot", *IDENTITIES):
        assert stat.S_IMODE((made / folder).stat().st_mode) == 0o700


@pytest.mark.parametrize(
    ("side", "common_name"),
    [("robot/router", ROUTER_COMMON_NAME), ("robot/vision", "vision.manami"), ("pc", LEARNER_COMMON_NAME)],
)
@pytest.mark.process
def test_each_identity_is_issued_by_the_ca_for_both_tls_ends(made: Path, side: str, common_name: str):
    ca = certificate(made / "ca" / "ca.pem")
    leaf = certificate(made / side / "cert.pem")
    assert (made / side / "ca.pem").read_bytes() == (made / "ca" / "ca.pem").read_bytes()
    leaf.verify_directly_issued_by(ca)  # raises if the signature or the issuer is wrong
    assert common_name_of(leaf.public_bytes(serialization.Encoding.PEM)) == common_name
    usages = leaf.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert set(usages) == {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}
    assert leaf.extensions.get_extension_for_class(x509.BasicConstraints).value.ca is False
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca is True
    key = serialization.load_pem_private_key((made / side / "key.pem").read_bytes(), password=None)
    assert key.public_key() == leaf.public_key()
    assert ca.not_valid_after_utc - ca.not_valid_before_utc == dt.timedelta(days=30)
    # 30 days from its own start, cut at the CA's end: issued a second after the CA (a busy machine),
    # a 30-day leaf of a 30-day CA ends with the CA
    thirty_days = leaf.not_valid_before_utc + dt.timedelta(days=30)
    assert leaf.not_valid_after_utc == min(thirty_days, ca.not_valid_after_utc)


@pytest.mark.process
def test_the_robot_certificate_names_its_hosts_and_loopback(made: Path):
    names = (
        certificate(made / "robot" / "router" / "cert.pem")
        .extensions.get_extension_for_class(x509.SubjectAlternativeName)
        .value
    )
    # MANAMI-7.local repeats manami-7.local (host names are case-insensitive): written once
    assert names.get_values_for_type(x509.DNSName) == ["manami-7.local", "localhost"]
    assert names.get_values_for_type(x509.IPAddress) == [
        ipaddress.ip_address("192.168.1.40"),
        ipaddress.ip_address("127.0.0.1"),
        ipaddress.ip_address("::1"),
    ]
    pc_names = (
        certificate(made / "pc" / "cert.pem").extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    )
    assert pc_names.get_values_for_type(x509.DNSName) == ["lab-pc"]


@pytest.mark.process
def test_existing_files_are_not_replaced_without_force(tmp_path: Path):
    out = tmp_path / "out"
    assert manami_certs("--out", str(out)).returncode == 0
    before = {relative: (out / relative).read_bytes() for relative in FILES}
    again = manami_certs("--out", str(out))
    assert again.returncode == 2
    assert (
        "already exist" in again.stderr
        and "--force" in again.stderr
        and str(out / "robot" / "audio" / "key.pem") in again.stderr
    )
    assert {relative: (out / relative).read_bytes() for relative in FILES} == before

    forced = manami_certs("--out", str(out), "--force")
    assert forced.returncode == 0, forced.stderr
    assert (out / "ca" / "ca.pem").read_bytes() != before["ca/ca.pem"]
    assert (out / "robot" / "audio" / "key.pem").read_bytes() != before["robot/audio/key.pem"]
    certificate(out / "robot" / "audio" / "cert.pem").verify_directly_issued_by(certificate(out / "ca" / "ca.pem"))
    assert stat.S_IMODE((out / "pc" / "key.pem").stat().st_mode) == 0o600
    assert not [p for p in out.rglob(".*") if p.is_file()]  # no temporary files left behind


@pytest.mark.process
def test_one_existing_key_is_enough_to_refuse_and_nothing_is_written(tmp_path: Path):
    (tmp_path / "out" / "pc").mkdir(parents=True)
    (tmp_path / "out" / "pc" / "key.pem").write_text("someone's key\n")
    refused = manami_certs("--out", str(tmp_path / "out"))
    assert refused.returncode == 2 and str(tmp_path / "out" / "pc" / "key.pem") in refused.stderr
    assert sorted(p.name for p in (tmp_path / "out").rglob("*")) == ["key.pem", "pc"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--robot", "bad host"], "'bad host' is neither a host name nor an IP address"),
        (["--robot", ""], "an empty host name"),
        (["--days", "0"], "at least 1 day, not 0"),
    ],
)
@pytest.mark.process
def test_bad_arguments_are_refused_by_name(tmp_path: Path, args: list[str], message: str):
    refused = manami_certs("--out", str(tmp_path / "out"), *args)
    assert refused.returncode == 2 and message in refused.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.process
def test_an_authority_reloaded_from_its_files_issues_certificates_it_signed(made: Path):
    ca = Authority.from_pem((made / "ca" / "ca.pem").read_bytes(), (made / "ca" / "ca-key.pem").read_bytes())
    issued = ca.issue("second-robot", ["robot2.local"], days=3)
    leaf = x509.load_pem_x509_certificate(issued.certificate_pem)
    leaf.verify_directly_issued_by(certificate(made / "ca" / "ca.pem"))
    assert common_name_of(issued.certificate_pem) == "second-robot"


def test_the_acl_grants_rights_to_the_identities_the_certificates_carry():
    """The router's ACL for robot ``manami`` (the config's default, and manami certs') knows each service's
    CN and the PC's, allows only, and denies the rest."""
    acl = access_control(["manami"], [LEARNER_COMMON_NAME])
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert [s["cert_common_names"] for s in acl["subjects"]] == [
        *([f"{spec.name}.manami"] for spec in ROBOT_IDENTITIES),
        [LEARNER_COMMON_NAME],
    ]
    assert [s.name for s in ROBOT_IDENTITIES] == ["audio", "range", "vision", "motion", "voice", "participant", "web"]
    assert all(rule["permission"] == "allow" for rule in acl["rules"])
    policies = {p["id"]: p for p in acl["policies"]}
    rules = {rule["id"] for rule in acl["rules"]}
    assert {r for p in policies.values() for r in p["rules"]} == rules  # every rule is some identity's


@pytest.mark.parametrize("deployed", [ROUTER_TLS_CONFIG, ROBOT_TLS_CONFIG, PC_TLS_CONFIG])
def test_the_deployed_configs_are_tls_only_with_mutual_authentication(deployed: Path):
    config = load_config(deployed)
    assert json.loads(config.get_json("transport/link/protocols")) == ["tls"]
    tls = json.loads(config.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    # the robot's identities are folders of /etc/manami/tls, one a service (the router's: router/)
    folder = {"router-tls.json5": "/etc/manami/tls/router"}.get(deployed.name, "/etc/manami/tls")
    assert tls["root_ca_certificate"] == f"{folder}/ca.pem"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    endpoints = json.loads(config.get_json("listen/endpoints" if "router" in deployed.name else "connect/endpoints"))
    assert endpoints and all(endpoint.startswith("tls/") for endpoint in endpoints)


@pytest.mark.process
def test_tls_config_entries_fit_zenoh_and_name_the_files(made: Path):
    files = TlsFiles.from_dir(made / "robot" / "router")
    config = insert_entries(zenoh.Config(), tls_config(files))
    tls = json.loads(config.get_json("transport/link/tls"))
    assert tls["root_ca_certificate"] == str(made / "robot" / "router" / "ca.pem")
    assert tls["listen_certificate"] == tls["connect_certificate"] == str(made / "robot" / "router" / "cert.pem")
    assert tls["listen_private_key"] == tls["connect_private_key"] == str(made / "robot" / "router" / "key.pem")
    assert tls["enable_mtls"] is True


@pytest.mark.process
def test_bad_tls_files_are_named(tmp_path: Path, made: Path):
    folder = tmp_path / "tls"
    folder.mkdir()
    with pytest.raises(SecurityConfigError, match=r"ca\.pem: cannot read the CA certificate"):
        tls_config(TlsFiles.from_dir(folder))
    for name in ("ca.pem", "cert.pem", "key.pem"):
        (folder / name).write_bytes((made / "robot" / "router" / name).read_bytes())
    (folder / "key.pem").chmod(0o644)
    with pytest.raises(SecurityConfigError, match=r"key\.pem: the private key is readable by others \(mode 0644\)"):
        tls_config(TlsFiles.from_dir(folder))
    (folder / "key.pem").chmod(0o600)
    (folder / "cert.pem").write_text("not a certificate\n")
    with pytest.raises(SecurityConfigError, match=r"cert\.pem: not a PEM certificate"):
        tls_config(TlsFiles.from_dir(folder))


def test_config_errors_name_the_file_or_key(tmp_path: Path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: 'router', transport: { link: { tls: { no_such_field: 1 } } } }")
    with pytest.raises(SecurityConfigError, match="bad.json5: not a valid zenoh config"):
        load_config(bad)
    with pytest.raises(SecurityConfigError, match="'transport/link/tls/no_such_field'"):
        insert_entries(zenoh.Config(), {"transport/link/tls/no_such_field": 1})
    open_router = tmp_path / "open.json5"
    open_router.write_text("{ mode: 'router', access_control: { enabled: false } }")
    with pytest.raises(SecurityConfigError, match="open.json5: access_control is not enabled"):
        access_control_config(open_router)


def test_endpoints_and_settings():
    assert tls_endpoint("manami.local", 7447) == "tls/manami.local:7447"
    assert tls_endpoint("::1", 7447) == "tls/[::1]:7447"
    assert TlsSettings().files() is None
    assert TlsSettings(dir="/etc/manami/tls").files() == TlsFiles(
        Path("/etc/manami/tls/ca.pem"), Path("/etc/manami/tls/cert.pem"), Path("/etc/manami/tls/key.pem")
    )
    assert TlsSettings(dir="/etc/manami/tls", key="/root/key.pem").files() == TlsFiles(
        Path("/etc/manami/tls/ca.pem"), Path("/etc/manami/tls/cert.pem"), Path("/root/key.pem")
    )
    with pytest.raises(SecurityConfigError, match=r"bus\.tls\.key: not set"):
        TlsSettings(ca="/a/ca.pem", cert="/a/cert.pem").files()
