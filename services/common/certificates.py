"""What a manami certificate says about its holder: its common name (CN, what the router's ACL matches)
and its role. Needs ``cryptography`` (the ``security`` extra); ``services.certs.authority`` issues them,
``services.common.security`` reads a service's own to refuse an identity made for another."""

from __future__ import annotations

from cryptography import x509
from cryptography.x509.oid import NameOID

from services.common.identities import LEGACY_ROLES


def role_of(certificate_pem: bytes) -> str | None:
    """The role (``ROLES``) a certificate was issued for: its OU, or the legacy CN's; ``None``: unknown."""
    certificate = x509.load_pem_x509_certificate(certificate_pem)
    units = certificate.subject.get_attributes_for_oid(NameOID.ORGANIZATIONAL_UNIT_NAME)
    if units:
        return str(units[0].value)
    return LEGACY_ROLES.get(common_name_of(certificate_pem))


def common_name_of(certificate_pem: bytes) -> str:
    """The CN of a PEM certificate (what the router's ACL matches)."""
    certificate = x509.load_pem_x509_certificate(certificate_pem)
    names = certificate.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    if not names:
        raise ValueError("the certificate has no common name")
    return str(names[0].value)
