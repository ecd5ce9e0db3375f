"""``[bus.tls]``: what a session's config gets from it, and the settings it refuses, naming the field."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from protocol.bus import BusSettings, resolved_mode, zenoh_config
from protocol.tls import SecurityConfigError, TlsSettings
from services.certs.authority import Authority
from services.common.identities import ROBOT_COMMON_NAME
from services.common.security import check_identity, own_identity
from services.up.command import require_loopback
from services.config import load_config
from services.testing import ROOT

from tests.security.conftest import ROBOT

if TYPE_CHECKING:
    from tests.security.conftest import Pki  # the pki fixture's type


def settings(pki: Pki, **fields) -> BusSettings:
    return BusSettings(tls=TlsSettings(dir=str(pki.service("audio"))), **fields)


def test_a_tls_session_is_a_client_that_speaks_mutual_tls_only(pki: Pki):
    config = zenoh_config(settings(pki, connect=("tls/127.0.0.1:7447",)))

    def get(key: str) -> object:
        return json.loads(config.get_json(key))

    assert get("mode") == "client"  # auto, though the router is on loopback: the ACL sees everything
    assert get("connect/endpoints") == ["tls/127.0.0.1:7447"]
    assert get("transport/link/protocols") == ["tls"]
    tls = get("transport/link/tls")
    audio = pki.service("audio")
    assert tls["root_ca_certificate"] == str(audio / "ca.pem")
    assert (tls["connect_certificate"], tls["connect_private_key"]) == (str(audio / "cert.pem"), str(audio / "key.pem"))
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    assert get("scouting/multicast/enabled") is False
    assert resolved_mode(BusSettings(connect=("tls/127.0.0.1:7447",))) == "peer"  # the same without TLS


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        (
            {"connect": ("tcp/127.0.0.1:7447",)},
            "bus.connect: 'tcp/127.0.0.1:7447' is not a TLS endpoint, but bus.tls is set; use 'tls/127.0.0.1:7447'",
        ),
        ({"listen": ("tcp/0.0.0.0:7447",), "mode": "client"}, "bus.listen: 'tcp/0.0.0.0:7447' is not a TLS endpoint"),
        ({"connect": ("tls/127.0.0.1:7447", "udp/10.0.0.1:7447")}, "bus.connect: 'udp/10.0.0.1:7447'"),
        ({"mode": "peer", "connect": ("tls/127.0.0.1:7447",)}, "bus.mode: a peer with bus.tls set"),
    ],
)
def test_what_tls_cannot_work_with_is_refused_naming_the_field(pki: Pki, fields, message):
    with pytest.raises(SecurityConfigError) as refused:
        zenoh_config(settings(pki, **fields))
    assert message in str(refused.value)


def test_a_missing_identity_file_is_named(pki: Pki, tmp_path: Path):
    missing = BusSettings(
        connect=("tls/127.0.0.1:7447",), tls=TlsSettings(dir=str(pki.service("audio")), cert=str(tmp_path / "no.pem"))
    )
    with pytest.raises(SecurityConfigError, match=f"{tmp_path / 'no.pem'}: cannot read the certificate"):
        zenoh_config(missing)


def test_the_tls_folder_comes_from_the_config_file_or_the_environment(tmp_path: Path):
    file = tmp_path / "robot.toml"
    file.write_text('[bus.tls]\ndir = "/etc/manami/tls"\n')
    assert load_config(file, environ={}).bus.tls.dir == "/etc/manami/tls"
    from_env = load_config(None, environ={"MANAMI__BUS__TLS__DIR": "/srv/tls"})
    assert from_env.bus.tls == TlsSettings(dir="/srv/tls") and from_env.bus.tls.enabled
    assert not load_config(None, environ={}).bus.tls.enabled


@pytest.mark.parametrize(
    ("service", "sets", "message"),
    [
        ("router", [], "router.listen: 'tcp/127.0.0.1:7447' is not a TLS endpoint"),
        (
            "router",
            ['router.access_control="/nonexistent/acl.json5"', 'router.listen=["tls/127.0.0.1:1"]'],
            "/nonexistent/acl.json5: no such zenoh config file",
        ),
        ("audio", ['bus.connect=["tcp/127.0.0.1:7447"]'], "bus.connect: 'tcp/127.0.0.1:7447' is not a TLS endpoint"),
        # the robot/ folder of every identity, as deploy/robot.toml gives it: manami run takes the service's own
        # (the image's services, started so, read /etc/manami/tls/cert.pem and stopped)
        ("robot/", ['bus.connect=["tcp/127.0.0.1:7447"]'], "bus.connect: 'tcp/127.0.0.1:7447' is not a TLS endpoint"),
    ],
)
@pytest.mark.process
def test_a_service_with_a_bad_tls_setting_stops_at_start(pki: Pki, service: str, sets: list[str], message: str):
    identity = json.dumps(str(pki.robot if service == "robot/" else pki.service(service)))
    service = "vision" if service == "robot/" else service
    argv = [sys.executable, "-m", "services.cli", "run", service, "--set", f"bus.tls.dir={identity}"]
    argv += ["--set", f"robot={json.dumps(ROBOT)}"]
    for item in sets:
        argv += ["--set", item]
    refused = subprocess.run(
        argv,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env={"PATH": "/usr/bin:/bin", "PYTHONUNBUFFERED": "1"},
    )
    assert refused.returncode == 78, refused.stderr  # EX_CONFIG: a launcher does not start it again
    assert f"manami {service}: " in refused.stderr and message in refused.stderr


def test_manami_up_tls_gives_each_service_its_own_identity(pki: Pki):
    from services.up.command import tls_identities

    made = pki.robot.parent
    assert tls_identities(str(made), ["router", "vision", "learner"]) == {
        "router": {"bus.tls.dir": str(made / "robot" / "router")},
        "vision": {"bus.tls.dir": str(made / "robot" / "vision")},
        "learner": {"bus.tls.dir": str(made / "pc")},
    }
    # the robot/ folder alone, as /etc/manami/tls on the robot
    assert tls_identities(str(pki.robot), ["voice", "learner"]) == {
        "voice": {"bus.tls.dir": str(pki.robot / "voice")},
        "learner": {"bus.tls.dir": str(pki.robot / "learner")},  # a learner on the robot
    }
    with pytest.raises(ValueError, match=r"no identity for the smell \(.*smell/cert.pem is missing"):
        tls_identities(str(pki.robot), ["smell"])


def test_one_folder_of_identities_gives_each_service_its_own(pki: Pki, tmp_path: Path):
    """deploy/robot.toml's one bus.tls.dir (the robot/ folder): each service takes its folder in it."""
    assert own_identity("vision", TlsSettings(dir=str(pki.robot))) == TlsSettings(dir=str(pki.robot / "vision"))
    assert own_identity("learner", TlsSettings(dir=str(pki.robot))) == TlsSettings(dir=str(pki.robot / "learner"))
    for kept in (TlsSettings(dir=str(pki.learner)), TlsSettings(dir=str(tmp_path)), TlsSettings()):
        assert own_identity("vision", kept) == kept  # an identity's own folder, no such folder, no TLS


def test_a_service_refuses_another_services_identity_and_the_old_shared_one(pki: Pki, tmp_path: Path):
    check_identity("vision", ROBOT, TlsSettings(dir=str(pki.service("vision"))))
    with pytest.raises(SecurityConfigError, match=r"is the identity 'vision.tls-robot', but this is the voice"):
        check_identity("voice", ROBOT, TlsSettings(dir=str(pki.service("vision"))))
    with pytest.raises(
        SecurityConfigError, match=r"but this is the vision of robot 'r9', whose identity is 'vision.r9'"
    ):
        check_identity("vision", "r9", TlsSettings(dir=str(pki.service("vision"))))
    ca = Authority.from_pem(
        (pki.robot.parent / "ca" / "ca.pem").read_bytes(), (pki.robot.parent / "ca" / "ca-key.pem").read_bytes()
    )
    shared = ca.issue(ROBOT_COMMON_NAME, ["localhost"], days=1, role="robot")
    (tmp_path / "cert.pem").write_bytes(shared.certificate_pem)
    with pytest.raises(SecurityConfigError, match="'manami-robot' all of a robot's services shared"):
        check_identity("vision", ROBOT, TlsSettings(dir=str(tmp_path), cert=str(tmp_path / "cert.pem")))


@pytest.mark.parametrize("listen", ["tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447", "tcp/127.0.0.2:1"])
def test_manami_up_without_tls_listens_on_loopback(listen: str):
    require_loopback(listen)


@pytest.mark.parametrize("listen", ["tcp/0.0.0.0:7447", "tcp/[::]:7447", "tcp/192.168.1.40:7447", "tcp/robot.local:1"])
def test_manami_up_without_tls_refuses_a_router_open_to_the_network(listen: str):
    with pytest.raises(SecurityConfigError) as refused:
        require_loopback(listen)
    assert str(refused.value).startswith(f"router.listen (--listen): {listen!r} is open to the network over plain TCP")
    assert "--tls DIR" in str(refused.value)
