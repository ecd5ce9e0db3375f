"""Zenoh over mutual TLS as config entries: the files of one identity, and the bus's ``[bus.tls]``.

One machine, one identity: a folder with ``ca.pem`` (the manami CA), ``cert.pem`` and ``key.pem``
(made by ``manami certs``). The robot's folder serves its router (listening) and its services
(connecting); the PC's folder serves the learner. The same entries work in every mode, because a
zenoh node reads the listen_* fields when it accepts and the connect_* fields when it dials.
``protocol.bus`` builds every session's config with them when ``bus.tls`` is set; the router's
access control is in ``services.common.security``.
"""

from __future__ import annotations

import json
import os
import stat
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from protocol.errors import Permanent

CA_FILE, CERT_FILE, KEY_FILE = "ca.pem", "cert.pem", "key.pem"


class SecurityConfigError(ValueError, Permanent):
    """A certificate or key file that is missing, unreadable, malformed or too open; or a TLS setting
    that cannot work (a plain-TCP endpoint, a peer)."""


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


class TlsSettings(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """``[bus.tls]`` (documented in deploy/manami.toml): this process's identity; all empty: plain TCP."""

    dir: str = ""
    ca: str = ""
    cert: str = ""
    key: str = ""

    @property
    def enabled(self) -> bool:
        return any((self.dir, self.ca, self.cert, self.key))

    def files(self) -> TlsFiles | None:
        """The identity's files (a path set on its own wins over the file in ``dir``); None: plain TCP."""
        if not self.enabled:
            return None
        base = TlsFiles.from_dir(self.dir) if self.dir else None
        paths: dict[str, Path] = {}
        for role in ("ca", "cert", "key"):
            value = getattr(self, role)
            if value:
                paths[role] = Path(value).expanduser().resolve()
            elif base is not None:
                paths[role] = getattr(base, role)
            else:
                raise SecurityConfigError(
                    f"bus.tls.{role}: not set (set bus.tls.dir, or all of bus.tls.ca, bus.tls.cert and bus.tls.key)"
                )
        return TlsFiles(**paths)


def require_tls_endpoints(field: str, endpoints: Iterable[str], because: str = "bus.tls is set") -> None:
    """With TLS on, every endpoint is ``tls/...``: a plain one would be refused by the other side (or,
    listening, be a side door around the certificates), so it stops the start naming ``field``."""
    for endpoint in endpoints:
        if endpoint.partition("/")[0] != "tls":
            address = endpoint.partition("/")[2] or endpoint
            raise SecurityConfigError(
                f"{field}: {endpoint!r} is not a TLS endpoint, but {because}; use 'tls/{address}'"
            )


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
