"""Test certificates and passwords for the secured network profile, made with ``cryptography``.

``create_bundle(folder, ["router=10.77.0.1", "controller", "robot"])`` makes (or reuses) a certificate
authority ``ca.pem``/``ca.key`` in ``folder`` and, for each name, ``<name>.pem``/``<name>.key``: an ECDSA
P-256 key and a certificate signed by the CA whose common name is the name (what an access-control
subject's ``cert_common_names`` matches) and whose subject alternative names are the name plus the
addresses after ``=`` (what a client checks against the endpoint it dials when ``verify_name_on_connect``
is on). Each certificate serves both to listen and to connect, so one file pair per host is enough for
mutual TLS. ``write_passwords`` makes the dictionary a router checks user/password logins against and
one password file per user for the clients.

These are for tests and lab set-ups; a site with its own PKI gives its own files to the profile instead.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import secrets
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from tactile_mw.errors import ConfigError
from tactile_mw.names import check_module_name

CA_CERT = "ca.pem"
CA_KEY = "ca.key"
PASSWORDS = "passwords.txt"
RESERVED = ("ca",)  # names whose files would overwrite the CA's


@dataclass(frozen=True)
class CertSpec:
    """One certificate to issue: its common name and extra DNS names or IP addresses."""

    name: str
    alt_names: tuple[str, ...] = ()

    @classmethod
    def parse(cls, text: str) -> CertSpec:
        """``"router=10.77.0.1,router.lab"`` -> CertSpec("router", ("10.77.0.1", "router.lab"))."""
        name, _, rest = text.partition("=")
        name = name.strip()
        try:
            check_module_name(name)
        except ConfigError:
            raise ConfigError(
                f"certificate name {name!r}: use letters, digits and '_', '.', '-' (e.g. router=10.0.0.1)"
            ) from None
        if name in RESERVED:
            raise ConfigError(f"certificate name {name!r} would overwrite {name}.pem; choose another name")
        alt = tuple(a.strip() for a in rest.split(",") if a.strip())
        return cls(name, alt)


def _write_private(path: Path, data: bytes) -> None:
    """Write a secret readable by its owner only."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as out:
        out.write(data)
    path.chmod(0o600)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _alt_name(text: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(text))
    except ValueError:
        return x509.DNSName(text)


def _validity(days: int) -> tuple[dt.datetime, dt.datetime]:
    if days < 1:
        raise ConfigError(f"certificate validity must be at least 1 day, not {days}")
    now = dt.datetime.now(dt.UTC)
    return now - dt.timedelta(minutes=5), now + dt.timedelta(days=days)


def make_ca(folder: Path, common_name: str = "tactile-mw test CA", days: int = 365) -> Path:
    """A self-signed certificate authority in ``folder``; returns the certificate's path."""
    folder.mkdir(parents=True, exist_ok=True)
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    start, end = _validity(days)
    cert = (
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
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    _write_private(folder / CA_KEY, _key_pem(key))
    (folder / CA_CERT).write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return folder / CA_CERT


def load_ca(folder: Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """The CA in ``folder``; a :class:`ConfigError` if it is missing or not one this module made."""
    cert_path, key_path = folder / CA_CERT, folder / CA_KEY
    if not cert_path.is_file() or not key_path.is_file():
        raise ConfigError(f"no certificate authority in {folder} (expected {CA_CERT} and {CA_KEY})")
    try:
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    except ValueError as exc:
        raise ConfigError(f"{folder}: {CA_CERT}/{CA_KEY} are not a PEM certificate and key ({exc})") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise ConfigError(f"{key_path}: expected an EC private key (made by `tmw certs create`)")
    return cert, key


def issue(folder: Path, spec: CertSpec, days: int = 365) -> tuple[Path, Path]:
    """Issue ``<name>.pem``/``<name>.key`` in ``folder``, signed by its CA; returns both paths."""
    ca_cert, ca_key = load_ca(folder)
    key = ec.generate_private_key(ec.SECP256R1())
    start, end = _validity(days)
    alt_names = [x509.DNSName(spec.name), *(_alt_name(a) for a in spec.alt_names)]
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, spec.name)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(min(end, ca_cert.not_valid_after_utc))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.SubjectAlternativeName(alt_names), critical=False)
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
            critical=False,
        )
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
        )
        .sign(ca_key, hashes.SHA256())
    )
    cert_path, key_path = folder / f"{spec.name}.pem", folder / f"{spec.name}.key"
    _write_private(key_path, _key_pem(key))
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert_path, key_path


def write_passwords(folder: Path, users: list[str], length: int = 24) -> list[Path]:
    """Fresh passwords: the router's dictionary ``passwords.txt`` (``user:password`` lines) and, for each
    user, ``<user>.password`` for a client profile's ``auth.password_file``; all owner-readable only.

    Users already in the dictionary keep their password, so hosts configured earlier still log in.
    """
    dictionary = folder / PASSWORDS
    existing = read_passwords(dictionary) if dictionary.is_file() else {}
    for user in users:
        try:
            check_module_name(user)  # also a file name: <user>.password
        except ConfigError:
            raise ConfigError(f"user name {user!r}: use letters, digits and '_', '.', '-' only") from None
        existing.setdefault(user, secrets.token_urlsafe(length))
    folder.mkdir(parents=True, exist_ok=True)
    _write_private(dictionary, "".join(f"{u}:{p}\n" for u, p in existing.items()).encode())
    written = [dictionary]
    for user in users:
        _write_private(folder / f"{user}.password", f"{existing[user]}\n".encode())
        written.append(folder / f"{user}.password")
    return written


def read_passwords(path: Path) -> dict[str, str]:
    """The ``user:password`` lines of a dictionary file."""
    result: dict[str, str] = {}
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            raise ConfigError(f"{path}:{number}: expected user:password")
        result[user] = password
    return result


def create_bundle(
    folder: Path, certs: list[str], users: list[str] | None = None, days: int = 365
) -> list[Path]:
    """A CA (kept if ``folder`` already has one), one certificate per spec, and a password dictionary.

    Returns the files written.
    """
    folder = folder.expanduser().resolve()
    written: list[Path] = []
    if not (folder / CA_CERT).is_file():
        written += [make_ca(folder, days=days), folder / CA_KEY]
    for text in certs:
        written += list(issue(folder, CertSpec.parse(text), days=days))
    if users:
        written += write_passwords(folder, users)
    return written
