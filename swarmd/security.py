"""Swarm PKI and the Zenoh security configuration built on it.

One swarm CA (ECDSA P-256) signs a certificate per robot and per operator. The certificate's
CN is the identity Zenoh's access control sees (`cert_common_names`); the kind (robot,
operator, router) is recorded twice — as the subject OU and as a `urn:swarmd:<kind>:<name>`
URI SAN — so a tool can tell them apart even though the ACL only matches on CN. Because the
ACL matches on CN alone, a name must never be issued as two kinds: `tools.ops.keys` refuses that,
and `access_control_config` refuses overlapping lists.

The names and kinds of members are in `swarmd.identities`; the Zenoh configuration built on
the certificates (mutual TLS, access control) is in `swarmd.zenoh_security`. Both are
importable from here as before.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, cast

from swarmd.errors import DeploymentError
from swarmd.identities import IDENTITY_KINDS, NAME_PATTERN, IdentityKind, validate_name
from swarmd.lazy import lazy_module
from swarmd.zenoh_security import ACL_MESSAGES, access_control_config, deep_merge, tls_config

if TYPE_CHECKING:
    from cryptography import exceptions as crypto_exceptions
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.hazmat.primitives.asymmetric.types import CertificatePublicKeyTypes
else:  # loaded at first use (`swarmd.lazy`): an unsigned, plain-TCP robot never needs them
    crypto_exceptions = lazy_module("cryptography.exceptions")
    x509 = lazy_module("cryptography.x509")
    hashes = lazy_module("cryptography.hazmat.primitives.hashes")
    serialization = lazy_module("cryptography.hazmat.primitives.serialization")
    ec = lazy_module("cryptography.hazmat.primitives.asymmetric.ec")

__all__ = [
    "ACL_MESSAGES",
    "IDENTITY_KINDS",
    "NAME_PATTERN",
    "ORGANIZATION",
    "SAN_PREFIX",
    "CertInfo",
    "CertificateError",
    "IdentityKind",
    "IssuedKey",
    "access_control_config",
    "check_certificate",
    "common_name",
    "deep_merge",
    "generate_ca",
    "identity_kind",
    "issue_certificate",
    "tls_config",
    "validate_name",
    "validity_window",
]

_SAN_PREFIX = "urn:swarmd:"
_ORG = "swarmd"
SAN_PREFIX = _SAN_PREFIX
"""Prefix of the `urn:swarmd:<kind>:<name>` URI SAN every member certificate carries."""
ORGANIZATION = _ORG
"""The O of every certificate the swarm CA issues."""
# A robot's clock may lag after a cold boot (no RTC battery, fake-hwclock): a certificate
# that starts "now" would be refused as not yet valid until NTP catches up.
_BACKDATE = dt.timedelta(days=1)


class CertificateError(DeploymentError, ValueError):
    """A certificate that must not be used; the message is one line, fit for a log."""


@dataclass(frozen=True)
class IssuedKey:
    key_pem: bytes
    cert_pem: bytes


@dataclass(frozen=True)
class CertInfo:
    common_name: str
    kind: IdentityKind
    not_before: dt.datetime
    not_after: dt.datetime
    fingerprint_sha256: str


# --- issuing ---------------------------------------------------------------------------


def _new_key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    # PKCS#8: what rustls (Zenoh's TLS) reads without surprises.
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def _utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def _validity(
    days: int,
    now: dt.datetime | None,
    not_before: dt.datetime | None,
    not_after: dt.datetime | None,
) -> tuple[dt.datetime, dt.datetime]:
    if days < 1:
        raise ValueError(f"validity must be at least 1 day, got {days}")
    now = now or _utcnow()
    start = not_before or now - _BACKDATE
    end = not_after or now + dt.timedelta(days=days)
    if end <= start:
        raise ValueError("certificate would end before it starts")
    return start, end


def validity_window(
    days: int,
    now: dt.datetime | None = None,
    not_before: dt.datetime | None = None,
    not_after: dt.datetime | None = None,
) -> tuple[dt.datetime, dt.datetime]:
    """(start, end) of a certificate issued now for `days`, backdated a day for robots
    whose clock lags; explicit bounds override. Raises ValueError on an empty window."""
    return _validity(days, now, not_before, not_after)


def common_name(cert: x509.Certificate) -> str:
    """The certificate's CN ("" if it has none)."""
    return _cn(cert)


def generate_ca(
    common_name: str = "swarmd CA", *, days: int = 3650, now: dt.datetime | None = None
) -> IssuedKey:
    key = _new_key()
    start, end = _validity(days, now, None, None)
    name = x509.Name(
        [
            x509.NameAttribute(x509.NameOID.ORGANIZATION_NAME, _ORG),
            x509.NameAttribute(x509.NameOID.COMMON_NAME, common_name),
        ]
    )
    ski = x509.SubjectKeyIdentifier.from_public_key(key.public_key())
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        # path_length=0: the swarm CA signs leaves only, never a sub-CA.
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(ski, critical=False)
        .sign(key, hashes.SHA256())
    )
    return IssuedKey(_key_pem(key), cert.public_bytes(serialization.Encoding.PEM))


def sign_leaf(
    ca: IssuedKey,
    name: str,
    kind: IdentityKind,
    public_key: CertificatePublicKeyTypes,
    start: dt.datetime,
    end: dt.datetime,
    *,
    usages: list[x509.ObjectIdentifier],
    usages_critical: bool,
    content_commitment: bool,
) -> bytes:
    """The CA-signed leaf certificate (PEM) for `name` of role `kind` with `public_key`:
    the role in the OU and in a ``urn:swarmd:<kind>:<name>`` SAN, the given extended key
    usages. Shared by the TLS certificates (`issue_certificate`) and the signing ones
    (`swarmd.signing.issue_signing_certificate`).

    Raises:
        ValueError: the CA key is not an EC key.
    """
    ca_cert = x509.load_pem_x509_certificate(ca.cert_pem)
    ca_key = serialization.load_pem_private_key(ca.key_pem, password=None)
    if not isinstance(ca_key, ec.EllipticCurvePrivateKey):
        raise ValueError("the CA key is not an EC key")
    subject = x509.Name(
        [
            x509.NameAttribute(x509.NameOID.ORGANIZATION_NAME, _ORG),
            x509.NameAttribute(x509.NameOID.ORGANIZATIONAL_UNIT_NAME, kind),
            x509.NameAttribute(x509.NameOID.COMMON_NAME, name),
        ]
    )
    ca_ski = ca_cert.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(ca_cert.subject)
        .public_key(public_key)
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=content_commitment,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=False,
                crl_sign=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.ExtendedKeyUsage(usages), critical=usages_critical)
        .add_extension(
            x509.SubjectAlternativeName(
                [x509.UniformResourceIdentifier(f"{_SAN_PREFIX}{kind}:{name}")]
            ),
            critical=False,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(public_key), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ca_ski), critical=False
        )
        .sign(ca_key, hashes.SHA256())
    )
    return cert.public_bytes(serialization.Encoding.PEM)


def issue_certificate(
    ca: IssuedKey,
    name: str,
    kind: IdentityKind,
    *,
    days: int = 365,
    now: dt.datetime | None = None,
    not_before: dt.datetime | None = None,
    not_after: dt.datetime | None = None,
) -> IssuedKey:
    """A leaf certificate for `name`, usable both to listen and to connect (peer mode)."""
    validate_name(name)
    if kind not in IDENTITY_KINDS:
        raise ValueError(f"unknown identity kind {kind!r}")
    start, end = _validity(days, now, not_before, not_after)
    key = _new_key()
    # Every peer both accepts (server) and dials (client) TLS links.
    usages = [x509.ExtendedKeyUsageOID.SERVER_AUTH, x509.ExtendedKeyUsageOID.CLIENT_AUTH]
    cert_pem = sign_leaf(
        ca,
        name,
        kind,
        key.public_key(),
        start,
        end,
        usages=usages,
        usages_critical=False,
        content_commitment=False,
    )
    return IssuedKey(_key_pem(key), cert_pem)


# --- checking --------------------------------------------------------------------------

PemSource = bytes | str | Path


def _read_pem(source: PemSource) -> tuple[bytes, str]:
    """(PEM bytes, a label for messages). A str holding PEM text is taken as PEM."""
    if isinstance(source, bytes):
        return source, "certificate"
    if isinstance(source, str) and "-----BEGIN" in source:
        return source.encode(), "certificate"
    path = Path(source)
    try:
        return path.read_bytes(), str(path)
    except OSError as exc:
        raise CertificateError(f"cannot read {path}: {exc.strerror or exc}") from exc


def _load_cert(source: PemSource) -> tuple[x509.Certificate, str]:
    data, label = _read_pem(source)
    try:
        return x509.load_pem_x509_certificate(data), label
    except ValueError as exc:
        raise CertificateError(f"{label} is not a PEM certificate") from exc


def _cn(cert: x509.Certificate) -> str:
    attrs = cert.subject.get_attributes_for_oid(x509.NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else ""


def identity_kind(cert_pem: PemSource) -> IdentityKind:
    """The kind ("robot", "operator", "router") from the OU and the URI SAN, which must agree."""
    cert, label = _load_cert(cert_pem)
    kinds: set[str] = {
        str(a.value)
        for a in cert.subject.get_attributes_for_oid(x509.NameOID.ORGANIZATIONAL_UNIT_NAME)
    }
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        san = None
    if san is not None:
        for uri in san.get_values_for_type(x509.UniformResourceIdentifier):
            if uri.startswith(_SAN_PREFIX):
                kinds.add(uri[len(_SAN_PREFIX) :].split(":", 1)[0])
    known = kinds & set(IDENTITY_KINDS)
    if len(known) != 1 or kinds - known:
        found = ", ".join(sorted(kinds)) or "none"
        raise CertificateError(f"{label} has no single swarmd identity kind (found: {found})")
    return cast(IdentityKind, known.pop())


def _fmt(t: dt.datetime) -> str:
    return t.astimezone(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def check_certificate(
    cert: PemSource,
    ca: PemSource,
    now: dt.datetime | None = None,
    *,
    key: PemSource | None = None,
    expect_name: str | None = None,
    expect_kind: IdentityKind | None = None,
) -> CertInfo:
    """Validate a member certificate before opening Zenoh; raise CertificateError (one line).

    Zenoh reports none of these problems: with a bad certificate `open()` still succeeds and
    the node just never sees a peer. Checking at start turns that silence into a clear exit.
    """
    now = now or _utcnow()
    if now.tzinfo is None:
        now = now.replace(tzinfo=dt.UTC)
    leaf, label = _load_cert(cert)
    ca_cert, ca_label = _load_cert(ca)

    try:
        bc = ca_cert.extensions.get_extension_for_class(x509.BasicConstraints).value
        is_ca = bc.ca
    except x509.ExtensionNotFound:
        is_ca = False
    if not is_ca:
        raise CertificateError(f"{ca_label} is not a CA certificate")
    if now > ca_cert.not_valid_after_utc:
        raise CertificateError(
            f"CA certificate {ca_label} expired {_fmt(ca_cert.not_valid_after_utc)}"
            f" (now {_fmt(now)})"
        )
    try:
        leaf.verify_directly_issued_by(ca_cert)
    except (ValueError, TypeError, crypto_exceptions.InvalidSignature) as exc:
        raise CertificateError(f"{label} is not signed by the swarm CA {ca_label}") from exc

    if now > leaf.not_valid_after_utc:
        raise CertificateError(
            f"certificate {label} (CN={_cn(leaf)}) expired {_fmt(leaf.not_valid_after_utc)}"
            f" (now {_fmt(now)})"
        )
    if now < leaf.not_valid_before_utc:
        raise CertificateError(
            f"certificate {label} (CN={_cn(leaf)}) is not valid before"
            f" {_fmt(leaf.not_valid_before_utc)} (now {_fmt(now)}; is the clock set?)"
        )
    kind = identity_kind(leaf.public_bytes(serialization.Encoding.PEM))
    cn = _cn(leaf)
    if expect_name is not None and cn != expect_name:
        raise CertificateError(f"certificate {label} is for {cn!r}, expected {expect_name!r}")
    if expect_kind is not None and kind != expect_kind:
        raise CertificateError(
            f"certificate {label} is a {kind} certificate, expected {expect_kind}"
        )
    if key is not None:
        key_data, key_label = _read_pem(key)
        try:
            private = serialization.load_pem_private_key(key_data, password=None)
        except (ValueError, TypeError) as exc:
            raise CertificateError(f"{key_label} is not an unencrypted PEM private key") from exc
        spki = serialization.PublicFormat.SubjectPublicKeyInfo
        if private.public_key().public_bytes(
            serialization.Encoding.DER, spki
        ) != leaf.public_key().public_bytes(serialization.Encoding.DER, spki):
            raise CertificateError(f"{key_label} does not belong to certificate {label}")
    return CertInfo(
        common_name=cn,
        kind=kind,
        not_before=leaf.not_valid_before_utc,
        not_after=leaf.not_valid_after_utc,
        fingerprint_sha256=leaf.fingerprint(hashes.SHA256()).hex(),
    )
