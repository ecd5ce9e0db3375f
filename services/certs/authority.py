"""A small private certificate authority for a robot's services (or a fleet's) and its PCs (learners).

Zenoh's TLS (rustls) authenticates both ends of every link against this CA, and its access control
(ACL) tells them apart by the certificate's common name (CN), so the CNs (``services.common.identities``)
are the identities the router's ACL (``services.certs.acl``) grants rights to; ``services.common.certificates``
reads a certificate's CN and role back.

Everything here is pure (no files): it returns PEM bytes. ``services.certs.command`` writes them.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
from dataclasses import dataclass

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from services.common.identities import CA_COMMON_NAME, DEFAULT_DAYS, ROLES


@dataclass(frozen=True)
class Issued:
    """One certificate and its private key, both PEM."""

    certificate_pem: bytes
    key_pem: bytes


def _new_key() -> ec.EllipticCurvePrivateKey:
    # P-256: rustls and every TLS stack accept it, and it is fast to make and check on a Pi
    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    # PKCS#8 unencrypted: what rustls reads; the file mode (0600) protects it
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _name(common_name: str, role: str | None = None) -> x509.Name:
    attributes = [x509.NameAttribute(NameOID.ORGANIZATION_NAME, "manami")]
    if role is not None:
        attributes.append(x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, role))
    attributes.append(x509.NameAttribute(NameOID.COMMON_NAME, common_name))
    return x509.Name(attributes)


def _validity(days: int) -> tuple[dt.datetime, dt.datetime]:
    if days < 1:
        raise ValueError(f"certificate validity must be at least 1 day, not {days}")
    # a little back-dating so a robot whose clock is a few minutes behind still accepts the certificate
    start = dt.datetime.now(dt.UTC) - dt.timedelta(hours=1)
    return start, start + dt.timedelta(days=days)


def subject_alternative_names(hosts: list[str] | tuple[str, ...]) -> list[x509.GeneralName]:
    """DNS names and IP addresses, in order, without repeats; an IP literal becomes an IP entry."""
    names: list[x509.GeneralName] = []
    seen: set[str] = set()
    for host in hosts:
        host = host.strip()
        if not host:
            raise ValueError("an empty host name was given for a certificate")
        if host.lower() in seen:
            continue
        seen.add(host.lower())
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            if any(c.isspace() or c in "/:@" for c in host):
                raise ValueError(f"{host!r} is neither a host name nor an IP address") from None
            names.append(x509.DNSName(host))
    return names


class Authority:
    """A CA key and certificate that can issue robot and learner certificates."""

    def __init__(self, key: ec.EllipticCurvePrivateKey, certificate: x509.Certificate) -> None:
        self.key = key
        self.certificate = certificate

    @classmethod
    def create(cls, days: int = DEFAULT_DAYS, common_name: str = CA_COMMON_NAME) -> Authority:
        key = _new_key()
        start, end = _validity(days)
        name = _name(common_name)
        certificate = (
            x509.CertificateBuilder()
            .subject_name(name)
            .issuer_name(name)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(start)
            .not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(
                x509.KeyUsage(
                    digital_signature=True,
                    key_cert_sign=True,
                    crl_sign=True,
                    content_commitment=False,
                    key_encipherment=False,
                    data_encipherment=False,
                    key_agreement=False,
                    encipher_only=False,
                    decipher_only=False,
                ),
                critical=True,
            )
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256())
        )
        return cls(key, certificate)

    @classmethod
    def from_pem(cls, certificate_pem: bytes, key_pem: bytes) -> Authority:
        """The CA ``manami certs`` wrote (``ca/ca.pem``, ``ca/ca-key.pem``), to issue more certificates."""
        key = serialization.load_pem_private_key(key_pem, password=None)
        if not isinstance(key, ec.EllipticCurvePrivateKey):
            raise ValueError("the CA key is not an elliptic-curve key made by manami certs")
        return cls(key, x509.load_pem_x509_certificate(certificate_pem))

    @property
    def certificate_pem(self) -> bytes:
        return self.certificate.public_bytes(serialization.Encoding.PEM)

    @property
    def key_pem(self) -> bytes:
        return _key_pem(self.key)

    def issue(
        self, common_name: str, hosts: list[str] | tuple[str, ...], days: int = DEFAULT_DAYS, role: str | None = None
    ) -> Issued:
        """A leaf certificate for both TLS ends (server and client auth), named ``hosts`` in its SAN.

        Both usages because a zenoh node with the same identity may listen (the robot's router) and
        connect (the robot's own services, the learner) with one certificate. ``role`` (one of
        ``ROLES``) goes into the OU, so a node can refuse an identity meant for another role.
        """
        if not common_name.strip():
            raise ValueError("a certificate needs a non-empty common name")
        if role is not None and role not in ROLES:
            raise ValueError(f"role {role!r} is not one of {', '.join(ROLES)}")
        key = _new_key()
        start, end = _validity(days)
        ca_not_after = self.certificate.not_valid_after_utc
        end = min(end, ca_not_after)  # a leaf outliving its CA would be refused anyway
        sans = subject_alternative_names(hosts or (common_name,))
        certificate = (
            x509.CertificateBuilder()
            .subject_name(_name(common_name, role))
            .issuer_name(self.certificate.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(start)
            .not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(
                x509.KeyUsage(
                    digital_signature=True,
                    key_cert_sign=False,
                    crl_sign=False,
                    content_commitment=False,
                    key_encipherment=False,
                    data_encipherment=False,
                    key_agreement=False,
                    encipher_only=False,
                    decipher_only=False,
                ),
                critical=True,
            )
            .add_extension(
                x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                critical=False,
            )
            .add_extension(x509.SubjectAlternativeName(sans), critical=False)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(self.key.public_key()), critical=False)
            .sign(self.key, hashes.SHA256())
        )
        return Issued(certificate.public_bytes(serialization.Encoding.PEM), _key_pem(key))
