"""`swarmctl keys`: the swarm CA and the robots', operators' and routers' certificates.

Layout of the key directory (default ./swarm-keys, created 0700):
    ca.crt  ca.key                      the swarm CA (keep ca.key off the robots)
    robots/NAME.crt  robots/NAME.key    one per robot, CN = the robot's agent id (TLS)
    robots/NAME.sign.crt  robots/NAME.sign.key
                                        the robot's Ed25519 message-signing identity
    operators/NAME.crt  operators/NAME.key
    operators/NAME.sign.crt  operators/NAME.sign.key
    routers/NAME.crt  routers/NAME.key  for a Zenoh router relaying an LTE swarm (routers
                                        relay messages, they never originate one)
Private keys are written 0600, certificates 0644, each file atomically. Both certificates
carry the role (robot, operator) as OU and URI SAN; the signing one is what receivers check
every event, command and control request against (`swarmd.signing`).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Annotated, NoReturn

import typer
from cryptography import x509

from swarmd.security import (
    IDENTITY_KINDS,
    IdentityKind,
    IssuedKey,
    check_certificate,
    generate_ca,
    issue_certificate,
    validate_name,
)
from swarmd.signing import Signer, issue_signing_certificate

app = typer.Typer(
    name="keys",
    help="Make the swarm's CA and the robot, operator and router certificates.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

DEFAULT_DIR = Path("swarm-keys")
_SUBDIR: dict[IdentityKind, str] = {"robot": "robots", "operator": "operators", "router": "routers"}

SIGNING_KINDS: tuple[IdentityKind, ...] = ("robot", "operator")
"""The kinds that originate messages and so get a signing identity."""


def signing_paths(key_dir: Path, kind: IdentityKind, name: str) -> tuple[Path, Path]:
    """(certificate, key) of an identity's Ed25519 signing pair in the key directory."""
    out = key_dir / _SUBDIR[kind]
    return out / f"{name}.sign.crt", out / f"{name}.sign.key"


DirOption = Annotated[
    Path, typer.Option("--dir", help="Key directory.", file_okay=False, show_default=True)
]
ForceOption = Annotated[bool, typer.Option("--force", help="Replace existing files.")]
CertDaysOption = Annotated[int, typer.Option(min=1, help="Validity in days.")]


def _fail(message: str) -> NoReturn:
    typer.echo(f"swarmctl keys: {message}", err=True)
    raise typer.Exit(2)


def _write(path: Path, data: bytes, mode: int) -> None:
    # Temp file + rename: an interrupted run never leaves a truncated key behind, and the
    # key is 0600 from its first byte (mkstemp creates it so).
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fchmod(f.fileno(), mode)
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _make_dir(path: Path) -> None:
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        _fail(f"cannot create {path}: {exc.strerror or exc}")
    if not path.is_dir():
        _fail(f"{path} is not a directory")


def _refuse_existing(paths: list[Path], force: bool) -> None:
    if force:
        return
    for p in paths:
        if p.exists():
            _fail(f"{p} exists (use --force to replace it)")


def _load_ca(key_dir: Path) -> IssuedKey:
    crt, key = key_dir / "ca.crt", key_dir / "ca.key"
    if not crt.is_file() or not key.is_file():
        _fail(f"no swarm CA in {key_dir} (run `swarmctl keys init --dir {key_dir}` first)")
    try:
        return IssuedKey(key_pem=key.read_bytes(), cert_pem=crt.read_bytes())
    except OSError as exc:
        _fail(f"cannot read the CA in {key_dir}: {exc.strerror or exc}")


def _name(name: str) -> str:
    try:
        return validate_name(name)
    except ValueError as exc:
        _fail(str(exc))


def _issue(kind: IdentityKind, name: str, key_dir: Path, days: int, force: bool) -> None:
    name = _name(name)
    ca = _load_ca(key_dir)
    # Zenoh's ACL matches the CN only: the same name as two kinds would hold both roles.
    for other in IDENTITY_KINDS:
        if other != kind and (key_dir / _SUBDIR[other] / f"{name}.crt").exists():
            _fail(f"{name!r} is already a {other} in {key_dir}; names must be unique across kinds")
    out = key_dir / _SUBDIR[kind]
    crt, key = out / f"{name}.crt", out / f"{name}.key"
    signs = kind in SIGNING_KINDS
    sign_crt, sign_key = signing_paths(key_dir, kind, name)
    _refuse_existing([crt, key, *([sign_crt, sign_key] if signs else [])], force)
    try:
        issued = issue_certificate(ca, name, kind, days=days)
        # What the daemon will check at start; failing here writes nothing.
        info = check_certificate(issued.cert_pem, ca.cert_pem)
        signing = issue_signing_certificate(ca, name, kind, days=days) if signs else None
        if signing is not None:
            Signer(signing.cert_pem, signing.key_pem)  # loads as the tools will
    except ValueError as exc:  # includes CertificateError: expired CA, key not the CA's
        _fail(f"cannot sign with the CA in {key_dir}: {exc}")
    _make_dir(out)
    _write(key, issued.key_pem, 0o600)
    _write(crt, issued.cert_pem, 0o644)
    typer.echo(f"{kind} {name}: {crt} {key} (valid until {info.not_after:%Y-%m-%d})")
    if signing is not None:
        _write(sign_key, signing.key_pem, 0o600)
        _write(sign_crt, signing.cert_pem, 0o644)
        typer.echo(f"{kind} {name} signing key: {sign_crt} {sign_key}")
    ca_end = x509.load_pem_x509_certificate(ca.cert_pem).not_valid_after_utc
    if ca_end < info.not_after:
        typer.echo(f"note: the CA expires first, on {ca_end:%Y-%m-%d}", err=True)


@app.command()
def init(
    key_dir: DirOption = DEFAULT_DIR,
    days: Annotated[int, typer.Option(min=1, help="CA validity in days.")] = 3650,
    name: Annotated[str, typer.Option(help="The CA's common name.")] = "swarmd CA",
    force: ForceOption = False,
) -> None:
    """Create the swarm CA (ca.crt, ca.key). --force replaces it and orphans every certificate."""
    _make_dir(key_dir)
    crt, key = key_dir / "ca.crt", key_dir / "ca.key"
    _refuse_existing([crt, key], force)
    ca = generate_ca(name, days=days)
    _write(key, ca.key_pem, 0o600)
    _write(crt, ca.cert_pem, 0o644)
    typer.echo(f"CA: {crt} {key}")


@app.command()
def robot(
    name: Annotated[str, typer.Argument(help="The robot's agent id (becomes the CN).")],
    key_dir: DirOption = DEFAULT_DIR,
    days: CertDaysOption = 365,
    force: ForceOption = False,
) -> None:
    """Issue robots/NAME.crt and robots/NAME.key."""
    _issue("robot", name, key_dir, days, force)


@app.command()
def operator(
    name: Annotated[str, typer.Argument(help="The operator's name (becomes the CN).")],
    key_dir: DirOption = DEFAULT_DIR,
    days: CertDaysOption = 365,
    force: ForceOption = False,
) -> None:
    """Issue operators/NAME.crt and operators/NAME.key."""
    _issue("operator", name, key_dir, days, force)


@app.command()
def router(
    name: Annotated[str, typer.Argument(help="The router's name (becomes the CN).")],
    key_dir: DirOption = DEFAULT_DIR,
    days: CertDaysOption = 365,
    force: ForceOption = False,
) -> None:
    """Issue routers/NAME.crt and routers/NAME.key for a Zenoh router."""
    _issue("router", name, key_dir, days, force)
