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
from services.common.config import load_config
from services.testing import ROOT

if TYPE_CHECKING:
    from tests.security.conftest import Pki  # the pki fixture's type


def settings(pki: Pki, **fields) -> BusSettings:
    return BusSettings(tls=TlsSettings(dir=str(pki.robot)), **fields)


def test_a_tls_session_is_a_client_that_speaks_mutual_tls_only(pki: Pki):
    config = zenoh_config(settings(pki, connect=("tls/127.0.0.1:7447",)))

    def get(key: str) -> object:
        return json.loads(config.get_json(key))

    assert get("mode") == "client"  # auto, though the router is on loopback: the ACL sees everything
    assert get("connect/endpoints") == ["tls/127.0.0.1:7447"]
    assert get("transport/link/protocols") == ["tls"]
    tls = get("transport/link/tls")
    assert tls["root_ca_certificate"] == str(pki.robot / "ca.pem")
    assert (tls["connect_certificate"], tls["connect_private_key"]) == (
        str(pki.robot / "cert.pem"),
        str(pki.robot / "key.pem"),
    )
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
        connect=("tls/127.0.0.1:7447",), tls=TlsSettings(dir=str(pki.robot), cert=str(tmp_path / "no.pem"))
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
    ],
)
@pytest.mark.process
def test_a_service_with_a_bad_tls_setting_stops_at_start(pki: Pki, service: str, sets: list[str], message: str):
    argv = [sys.executable, "-m", "services.cli", "run", service, "--set", f"bus.tls.dir={json.dumps(str(pki.robot))}"]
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
