"""End-to-end message signatures: Ed25519 keys certified by the swarm CA with their role.

Every identity holds, beside its TLS certificate (ECDSA P-256, for Zenoh's links), a
signing certificate: an Ed25519 key, issued by the same swarm CA, with the role (robot or
operator) as the subject OU and as the `urn:swarmd:<role>:<name>` URI SAN, and with the
extended key usage `SIGNING_EKU` only, so a TLS certificate cannot sign messages and a
signing certificate cannot open links. The originator of a message signs it
(`Signer.sign`, framed by `protocol.signed`); whoever relays or stores it forwards the
bytes unchanged, and each receiver checks originator and role with a `Verifier`, so a
robot can serve a stored operator command to a late joiner but cannot forge one.

Rules (`ORIGINATORS`): robots and operators may originate events; only operators may
originate commands, no-go zones and control requests; only robots c_k updates and states. The signer
must be the identity the message names (`originator`): an event's `origin`, a command's,
zone's or control request's `operator`, a c_k's or state's `agent`.

Rejection reasons (`SignatureError.code`, stable keys for counters; `REJECTIONS`):

- "unsigned": a plain message where signatures are required.
- "malformed": bytes framed as a signed envelope that do not parse as one.
- "unknown_signer": a certificate not issued by this swarm's CA, not a signing
  certificate (EKU, Ed25519 key, role), unparsable, or not for the signer named.
- "cert_expired", "cert_not_yet_valid": outside the certificate's validity at `now`.
- "bad_signature": the signature does not verify over the bytes received.
- "wrong_role": the signer's role may not originate this kind of message.
- "origin_mismatch": the message names another originator than its signer.

A swarm without TLS (the local simulation) may run unsigned: `[security]
require_signatures = false` (the default when no `[zenoh.tls]` is configured); the daemon
then logs `UNSIGNED_WARNING` once at start and accepts plain and signed messages alike.
"""

from __future__ import annotations

import datetime as dt
import hashlib
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Final, Literal, cast

from protocol import codec
from protocol.models import (
    AgentState,
    CkUpdate,
    ControlRequest,
    Event,
    Message,
    OperatorCommand,
    Zone,
)
from protocol.signed import SignedEnvelope, decode_signed, encode_signed, is_signed
from swarmd.config import DaemonConfig
from swarmd.errors import SwarmdError
from swarmd.lazy import lazy_module
from swarmd.security import (
    CertificateError,
    IdentityKind,
    IssuedKey,
    common_name,
    identity_kind,
    sign_leaf,
    validate_name,
    validity_window,
)

if TYPE_CHECKING:
    from cryptography import exceptions as crypto_exceptions
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import ed25519
else:  # loaded at first use (`swarmd.lazy`): an unsigned swarm never needs them
    crypto_exceptions = lazy_module("cryptography.exceptions")
    x509 = lazy_module("cryptography.x509")
    serialization = lazy_module("cryptography.hazmat.primitives.serialization")
    ed25519 = lazy_module("cryptography.hazmat.primitives.asymmetric.ed25519")

__all__ = [
    "ORIGINATORS",
    "REJECTIONS",
    "UNSIGNED_WARNING",
    "NodeSecurity",
    "Opened",
    "RejectionCode",
    "SignatureError",
    "Signer",
    "Verifier",
    "issue_signing_certificate",
    "node_security",
    "open_message",
    "originator",
    "wire",
]

SIGNING_EKU_OID: Final = "2.25.248524179878397050919749688485926012359"
"""Extended key usage "swarmd message signing" (a UUID OID, no registry needed)."""


@cache
def signing_eku() -> x509.ObjectIdentifier:
    """`SIGNING_EKU_OID` as cryptography's object (built at first use: see `swarmd.lazy`)."""
    return x509.ObjectIdentifier(SIGNING_EKU_OID)


def __getattr__(name: str) -> object:
    if name == "SIGNING_EKU":  # the name it had when cryptography loaded at import
        return signing_eku()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


RejectionCode = Literal[
    "unsigned",
    "malformed",
    "unknown_signer",
    "cert_expired",
    "cert_not_yet_valid",
    "bad_signature",
    "wrong_role",
    "origin_mismatch",
]
REJECTIONS: Final[tuple[RejectionCode, ...]] = (
    "unsigned",
    "malformed",
    "unknown_signer",
    "cert_expired",
    "cert_not_yet_valid",
    "bad_signature",
    "wrong_role",
    "origin_mismatch",
)

ORIGINATORS: Final[Mapping[type[Message], frozenset[IdentityKind]]] = {
    Event: frozenset({"robot", "operator"}),
    OperatorCommand: frozenset({"operator"}),
    Zone: frozenset({"operator"}),
    ControlRequest: frozenset({"operator"}),
    CkUpdate: frozenset({"robot"}),
    AgentState: frozenset({"robot"}),
}
"""Which roles may originate each kind of message."""

UNSIGNED_WARNING: Final = (
    "signatures are off ([security] require_signatures = false): any peer can forge "
    "events, commands and control requests; use this only in a local simulation"
)
"""The one line a daemon logs at start when it runs unsigned."""


class SignatureError(SwarmdError, ValueError):
    """A message whose signature or signer is not acceptable; `code` is in REJECTIONS."""

    def __init__(self, code: RejectionCode, detail: str) -> None:
        super().__init__(code, detail)
        self.code: RejectionCode = code
        self.detail = detail

    def __str__(self) -> str:
        return f"{self.code}: {self.detail}"


def originator(message: Message) -> str:
    """The identity a message says originated it, which must be its signer."""
    if isinstance(message, Event):
        return message.origin
    if isinstance(message, OperatorCommand | ControlRequest | Zone):
        return message.operator
    return message.agent


# --------------------------------------------------------------------------- issuing


def issue_signing_certificate(
    ca: IssuedKey,
    name: str,
    kind: IdentityKind,
    *,
    days: int = 365,
    now: dt.datetime | None = None,
    not_before: dt.datetime | None = None,
    not_after: dt.datetime | None = None,
) -> IssuedKey:
    """An Ed25519 signing key and its certificate for `name` with role `kind`, by the CA.

    Raises:
        ValueError: on a bad name or kind, a CA key that is not EC, an empty validity.
    """
    validate_name(name)
    if kind not in ("robot", "operator"):
        raise ValueError(f"only robots and operators sign messages, got kind {kind!r}")
    start, end = validity_window(days, now, not_before, not_after)
    key = ed25519.Ed25519PrivateKey.generate()
    # Only the signing usage: a TLS certificate and a signing one cannot stand in for
    # each other.
    cert_pem = sign_leaf(
        ca,
        name,
        kind,
        key.public_key(),
        start,
        end,
        usages=[signing_eku()],
        usages_critical=True,
        content_commitment=True,
    )
    key_pem = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    return IssuedKey(key_pem, cert_pem)


# --------------------------------------------------------------------------- signing


class Signer:
    """An identity's signing key and certificate; signs what that identity originates."""

    def __init__(self, cert_pem: bytes, key_pem: bytes) -> None:
        """Raises CertificateError (one line) if the pair is not a usable signing identity."""
        try:
            cert = x509.load_pem_x509_certificate(cert_pem)
        except ValueError as exc:
            raise CertificateError("signing certificate is not a PEM certificate") from exc
        try:
            key = serialization.load_pem_private_key(key_pem, password=None)
        except (ValueError, TypeError) as exc:
            raise CertificateError("signing key is not an unencrypted PEM private key") from exc
        if not isinstance(key, ed25519.Ed25519PrivateKey):
            raise CertificateError("signing key is not an Ed25519 key")
        raw = serialization.Encoding.Raw, serialization.PublicFormat.Raw
        public = cert.public_key()
        if not isinstance(public, ed25519.Ed25519PublicKey) or (
            public.public_bytes(*raw) != key.public_key().public_bytes(*raw)
        ):
            raise CertificateError("signing key does not belong to the signing certificate")
        if signing_eku() not in _usages(cert):
            raise CertificateError("certificate is not a swarmd signing certificate")
        self.name = common_name(cert)
        self.kind = identity_kind(cert_pem)
        self.certificate = cert.public_bytes(serialization.Encoding.DER)
        self._key = key

    @classmethod
    def from_files(cls, cert: Path, key: Path) -> Signer:
        """Raises CertificateError naming the file that cannot be read or used."""
        try:
            cert_pem, key_pem = Path(cert).read_bytes(), Path(key).read_bytes()
        except OSError as exc:
            raise CertificateError(f"cannot read {exc.filename}: {exc.strerror}") from exc
        return cls(cert_pem, key_pem)

    def sign_bytes(self, message: bytes) -> bytes:
        """A signed envelope around a message's wire bytes."""
        envelope = SignedEnvelope(message, self.name, self.certificate, b"")
        signature = self._key.sign(envelope.payload())
        return encode_signed(SignedEnvelope(message, self.name, self.certificate, signature))

    def sign(self, message: Message) -> bytes:
        """The signed wire bytes of `message` (encode, then `sign_bytes`).

        Raises:
            ValueError: if this identity is not the message's originator, so a tool
                cannot send what every receiver would reject as "origin_mismatch".
        """
        if originator(message) != self.name:
            raise ValueError(
                f"{type(message).__name__} names {originator(message)!r} as its originator; "
                f"this key signs for {self.name!r}"
            )
        return self.sign_bytes(codec.encode(message))


def _usages(cert: x509.Certificate) -> list[x509.ObjectIdentifier]:
    try:
        return list(cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value)
    except x509.ExtensionNotFound:
        return []


# --------------------------------------------------------------------------- verifying


@dataclass(frozen=True)
class Opened:
    """An admitted message: the model, its verified signer and role (None when the swarm
    runs unsigned and the message was plain), and `wire`, the bytes to store and forward
    unchanged."""

    message: Message
    signer: str | None
    role: IdentityKind | None
    wire: bytes


@dataclass(frozen=True)
class _Identity:
    name: str
    role: IdentityKind
    key: ed25519.Ed25519PublicKey
    not_before: float
    not_after: float


class Verifier:
    """Checks signed envelopes against the swarm CA; pure (the caller passes `now`).

    Certificates are checked once and cached (bounded, least recently used first out);
    a rejected certificate is remembered too, so a flood of one bad certificate costs a
    dictionary lookup per message.
    """

    def __init__(self, ca_cert_pem: bytes, *, cache_size: int = 1024) -> None:
        """Raises CertificateError if `ca_cert_pem` is not a CA certificate."""
        try:
            self._ca = x509.load_pem_x509_certificate(ca_cert_pem)
        except ValueError as exc:
            raise CertificateError("the swarm CA is not a PEM certificate") from exc
        try:
            is_ca = self._ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        except x509.ExtensionNotFound:
            is_ca = False
        if not is_ca:
            raise CertificateError("the swarm CA certificate is not a CA certificate")
        if cache_size < 1:
            raise ValueError(f"cache_size must be >= 1, got {cache_size}")
        self._cache_size = cache_size
        self._known: OrderedDict[bytes, _Identity | SignatureError] = OrderedDict()
        # Digests of envelopes whose signature verified: the same message heard again (a
        # relay, every peer's anti-entropy reply) costs a hash, not an Ed25519 check.
        self._verified: OrderedDict[bytes, None] = OrderedDict()
        self._verified_size = 16 * cache_size

    @classmethod
    def from_file(cls, ca: Path) -> Verifier:
        try:
            return cls(Path(ca).read_bytes())
        except OSError as exc:
            raise CertificateError(f"cannot read {ca}: {exc.strerror}") from exc

    def verify(self, data: bytes, now: float, expected: type[Message] | None = None) -> Opened:
        """Admit signed bytes at wall-clock time `now` (Unix seconds), or raise.

        `expected` restricts the message type as in `protocol.codec.decode`.

        Raises:
            SignatureError: for the reasons in the module docstring ("unsigned" for a
                plain message).
            protocol.codec.DecodeError: if the signed message itself is invalid.
        """
        try:
            envelope = decode_signed(data)
        except codec.DecodeError as err:
            if not is_signed(data):
                raise SignatureError("unsigned", "the message carries no signature") from None
            raise SignatureError("malformed", str(err)) from None
        identity = self._identity(envelope.certificate, now)
        if identity.name != envelope.signer:
            raise SignatureError(
                "unknown_signer",
                f"certificate is for {identity.name!r}, not the signer {envelope.signer!r}",
            )
        digest = hashlib.sha256(data).digest()
        if digest in self._verified:
            self._verified.move_to_end(digest)
        else:
            try:
                identity.key.verify(envelope.signature, envelope.payload())
            except crypto_exceptions.InvalidSignature:
                raise SignatureError(
                    "bad_signature", f"signature of {envelope.signer!r} does not verify"
                ) from None
            self._verified[digest] = None
            if len(self._verified) > self._verified_size:
                self._verified.popitem(last=False)
        message = _decode(envelope.message, expected)
        _check_origin(message, identity.name, identity.role)
        return Opened(message, identity.name, identity.role, bytes(data))

    def _identity(self, certificate: bytes, now: float) -> _Identity:
        cached = self._known.get(certificate)
        if cached is None:
            cached = self._check_certificate(certificate)
            self._known[certificate] = cached
            if len(self._known) > self._cache_size:
                self._known.popitem(last=False)
        else:
            self._known.move_to_end(certificate)
        if isinstance(cached, SignatureError):
            raise cached
        if now > cached.not_after:
            raise SignatureError("cert_expired", f"certificate of {cached.name!r} expired")
        if now < cached.not_before:
            raise SignatureError(
                "cert_not_yet_valid", f"certificate of {cached.name!r} is not valid yet"
            )
        return cached

    def _check_certificate(self, certificate: bytes) -> _Identity | SignatureError:
        # Hostile DER reaches the parser: it raises several unrelated types (InvalidVersion,
        # UnsupportedAlgorithm, ValueError...), which all mean the same thing for a peer.
        try:
            return self._parse_certificate(certificate)
        except Exception as exc:
            detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            return SignatureError("unknown_signer", f"certificate does not parse: {detail}")

    def _parse_certificate(self, certificate: bytes) -> _Identity | SignatureError:
        cert = x509.load_der_x509_certificate(certificate)
        try:
            cert.verify_directly_issued_by(self._ca)
        except (ValueError, TypeError, crypto_exceptions.InvalidSignature):
            return SignatureError("unknown_signer", "certificate is not from the swarm CA")
        public = cert.public_key()
        if not isinstance(public, ed25519.Ed25519PublicKey) or signing_eku() not in _usages(cert):
            return SignatureError("unknown_signer", "not a swarmd signing certificate")
        try:
            role = identity_kind(cert.public_bytes(serialization.Encoding.PEM))
            name = validate_name(common_name(cert))
        except ValueError as err:  # CertificateError included
            return SignatureError("unknown_signer", str(err).splitlines()[0])
        return _Identity(
            name,
            role,
            public,
            cert.not_valid_before_utc.timestamp(),
            cert.not_valid_after_utc.timestamp(),
        )


def _check_origin(message: Message, signer: str, role: IdentityKind) -> None:
    allowed = ORIGINATORS[type(message)]
    if role not in allowed:
        raise SignatureError(
            "wrong_role",
            f"a {role} ({signer!r}) may not originate a {codec.TAGS[type(message)]!r} message",
        )
    if originator(message) != signer:
        raise SignatureError(
            "origin_mismatch",
            f"message names {originator(message)!r} as originator, signed by {signer!r}",
        )


def open_message(
    data: bytes,
    now: float,
    verifier: Verifier | None,
    expected: type[Message] | None = None,
) -> Opened:
    """Admit received bytes: verified with `verifier`, or unsigned-tolerant without one.

    With a verifier (signatures required) this is `verifier.verify`. Without one (the
    swarm runs unsigned), a plain message is decoded as it is and a signed one is
    unwrapped without checking it (`signer` is then the claimed one, `role` None).

    Raises:
        SignatureError: see `Verifier.verify` ("malformed" only, without a verifier).
        protocol.codec.DecodeError: if the message itself is invalid.
    """
    if verifier is not None:
        return verifier.verify(data, now, expected)
    if is_signed(data):
        try:
            envelope = decode_signed(data)
        except codec.DecodeError as err:
            raise SignatureError("malformed", str(err)) from None
        inner, signer = envelope.message, envelope.signer
    else:
        inner, signer = data, None
    return Opened(_decode(inner, expected), signer, None, bytes(data))


def _decode(data: bytes, expected: type[Message] | None) -> Message:
    if expected is None:
        return codec.decode(data)
    return cast(Message, codec.decode(data, cast("type[Event]", expected)))


def wire(message: Message, signer: Signer | None) -> bytes:
    """The bytes to publish: signed by `signer`, or plain `codec.encode` without one."""
    return codec.encode(message) if signer is None else signer.sign(message)


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class NodeSecurity:
    """What a daemon needs to admit and originate messages, from its config."""

    verifier: Verifier | None
    """Checks every received event, command and control request; None: unsigned swarm."""
    signer: Signer | None
    """Signs what this node originates; None: it has no signing key."""
    warning: str | None
    """`UNSIGNED_WARNING`, to log once at start, when signatures are off."""


def node_security(config: DaemonConfig) -> NodeSecurity:
    """The verifier, signer and start warning `config` asks for.

    Raises:
        CertificateError: if a configured CA, certificate or key cannot be read or used, or
            the signing identity is not the daemon's own agent id.
    """
    verifier = None
    if config.signatures_required:
        assert config.signature_ca is not None  # the config validator guarantees it
        verifier = Verifier.from_file(config.signature_ca)
    signer = None
    security = config.security
    if security.signing_cert is not None and security.signing_key is not None:
        signer = Signer.from_files(security.signing_cert, security.signing_key)
        if signer.name != config.agent:
            raise CertificateError(
                f"signing certificate {security.signing_cert} is for {signer.name!r}, "
                f"not this agent {config.agent!r}"
            )
    return NodeSecurity(verifier, signer, None if verifier is not None else UNSIGNED_WARNING)
