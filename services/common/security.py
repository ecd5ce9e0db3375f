"""Zenoh over mutual TLS, and the router's access control, as config entries.

One machine, one identity: a folder with ``ca.pem`` (the manami CA), ``cert.pem`` and ``key.pem``
(made by ``manami certs``). The robot's folder serves its router (listening) and its services
(connecting); the PC's folder serves the learner. The same entries work in every mode, because a
zenoh node reads the listen_* fields when it accepts and the connect_* fields when it dials.

Use::

    config = zenoh.Config()            # mode, endpoints, scouting as usual
    insert_entries(config, tls_config(TlsFiles.from_dir("/etc/manami/tls")))
    # on the robot's router only:
    insert_entries(config, {"access_control": access_control_config()})

The ACL itself lives in ``deploy/zenoh/router-tls.json5`` (the one copy); ``access_control_config``
reads it from there.
"""

from __future__ import annotations

import json
import os
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

#: A folder holding ca.pem, cert.pem and key.pem; the services use TLS when it is set.
TLS_DIR_ENV = "MANAMI_TLS_DIR"
CA_FILE, CERT_FILE, KEY_FILE = "ca.pem", "cert.pem", "key.pem"

DEPLOY_ZENOH = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
ROUTER_TLS_CONFIG = DEPLOY_ZENOH / "router-tls.json5"
ROBOT_TLS_CONFIG = DEPLOY_ZENOH / "robot-tls.json5"
PC_TLS_CONFIG = DEPLOY_ZENOH / "pc-tls.json5"


class SecurityConfigError(ValueError):
    """A certificate or key file that is missing, unreadable, malformed or too open."""


@dataclass(frozen=True)
class TlsFiles:
    """The three files one zenoh node needs for mutual TLS."""

    ca: Path
    cert: Path
    key: Path

    @classmethod
    def from_dir(cls, folder: str | os.PathLike[str]) -> TlsFiles:
        folder = Path(folder).expanduser().resolve()
        return cls(folder / CA_FILE, folder / CERT_FILE, folder / KEY_FILE)

    def check(self) -> None:
        """Raise ``SecurityConfigError`` naming the file when one is missing, not PEM, or the key is
        readable by others (zenoh would read it anyway; a leaked key is someone else's identity)."""
        for role, path, marker in (
            ("CA certificate", self.ca, b"-----BEGIN CERTIFICATE-----"),
            ("certificate", self.cert, b"-----BEGIN CERTIFICATE-----"),
            ("private key", self.key, b"PRIVATE KEY-----"),
        ):
            try:
                head = path.read_bytes()[:4096]
            except OSError as exc:
                raise SecurityConfigError(f"{path}: cannot read the {role}: {exc.strerror}") from exc
            if marker not in head:
                raise SecurityConfigError(f"{path}: not a PEM {role} (expected {marker.decode()!r})")
        mode = stat.S_IMODE(self.key.stat().st_mode)
        if mode & 0o077:
            raise SecurityConfigError(
                f"{self.key}: the private key is readable by others (mode {mode:04o}); run chmod 600 on it"
            )


def tls_files_from_env(environ: Mapping[str, str] = os.environ) -> TlsFiles | None:
    """``TlsFiles`` of ``$MANAMI_TLS_DIR``, or None when it is not set (plain TCP)."""
    folder = environ.get(TLS_DIR_ENV)
    return TlsFiles.from_dir(folder) if folder else None


def tls_config(files: TlsFiles, *, verify_name: bool = True, check: bool = True) -> dict[str, Any]:
    """Config entries (``key path -> value``) for mutual TLS with ``files``, and TLS only.

    ``verify_name``: a connecting node checks that the certificate of the node it dials names the
    host it dialled (its SAN). Keep it on; the robot's certificate names its host and loopback.
    """
    if check:
        files.check()
    tls = "transport/link/tls"
    return {
        # a node with TLS set up accepts and dials nothing else: no plain-TCP side door
        "transport/link/protocols": ["tls"],
        f"{tls}/root_ca_certificate": str(files.ca),
        f"{tls}/listen_certificate": str(files.cert),
        f"{tls}/listen_private_key": str(files.key),
        f"{tls}/connect_certificate": str(files.cert),
        f"{tls}/connect_private_key": str(files.key),
        f"{tls}/enable_mtls": True,
        f"{tls}/verify_name_on_connect": verify_name,
        # an expired certificate ends the link instead of staying trusted until the next reconnect
        f"{tls}/close_link_on_expiration": True,
    }


def access_control_config(path: str | os.PathLike[str] = ROUTER_TLS_CONFIG) -> dict[str, Any]:
    """The ``access_control`` section of the router config at ``path`` (by default the deployed one)."""
    config = load_config(path)
    acl = json.loads(config.get_json("access_control"))
    if not acl.get("enabled"):
        raise SecurityConfigError(f"{path}: access_control is not enabled")
    return acl


def router_security_config(files: TlsFiles) -> dict[str, Any]:
    """Everything the robot's router needs on top of mode and endpoints: mTLS and the ACL."""
    return {**tls_config(files), "access_control": access_control_config()}


def load_config(path: str | os.PathLike[str]) -> zenoh.Config:
    """A zenoh config from a JSON5 file; a bad file raises naming it."""
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise SecurityConfigError(f"{path}: not a valid zenoh config: {exc}") from exc


def insert_entries(config: zenoh.Config, entries: Mapping[str, Any]) -> zenoh.Config:
    """Insert ``key path -> value`` entries into ``config`` (zenoh checks every key against its schema)."""
    for key, value in entries.items():
        try:
            config.insert_json5(key, json.dumps(value))
        except zenoh.ZError as exc:
            raise SecurityConfigError(f"zenoh config {key!r} = {value!r}: {exc}") from exc
    return config


def tls_endpoint(host: str, port: int) -> str:
    """``tls/host:port``; IPv6 literals get their brackets."""
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return f"tls/{host}:{port}"
