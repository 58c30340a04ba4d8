"""A self-signed TLS certificate for a remote console that has none (``serve --self-signed``).

A certificate from the clinic's IT (or a name with a certificate from a public authority) is
the right one: the browser then checks by itself that it reached this console. A self-signed
one encrypts as well, but the browser cannot tell it from an impostor's: it warns once, and
whoever opens the console should compare the SHA-256 fingerprint it shows with the one
``serve`` prints (docs/therapist-guide.md). Made with the ``cryptography`` package: an ECDSA
P-256 key, valid ``VALID_DAYS``, for the names the console is reached by.
"""

from __future__ import annotations

import datetime
import ipaddress
import socket
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from app.storage.files import write_atomic

VALID_DAYS = 90
CERT_NAME, KEY_NAME = "console-cert.pem", "console-key.pem"


def _names(host: str) -> list[x509.GeneralName]:
    """localhost, 127.0.0.1, this machine's name, and ``host`` (an address or a name)."""
    out: list[x509.GeneralName] = [x509.DNSName("localhost"),
                                   x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]  # fmt: skip
    for name in {socket.gethostname(), host}:
        if not name or name in ("0.0.0.0", "::"):
            continue
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(name)))
        except ValueError:
            out.append(x509.DNSName(name))
    return list(dict.fromkeys(out))


def self_signed(folder: Path, host: str) -> tuple[Path, Path]:
    """The certificate and key in ``folder`` (made there, the key readable by this user only,
    if either is missing or the certificate has expired): their paths."""
    cert_path, key_path = Path(folder) / CERT_NAME, Path(folder) / KEY_NAME
    now = datetime.datetime.now(datetime.UTC)
    if cert_path.is_file() and key_path.is_file():
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        if cert.not_valid_after_utc > now + datetime.timedelta(days=1):
            return cert_path, key_path
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "cp-play console")])
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
        .add_extension(x509.SubjectAlternativeName(_names(host)), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .sign(key, hashes.SHA256())
    )
    write_atomic(key_path, key.private_bytes(serialization.Encoding.PEM,
                                             serialization.PrivateFormat.PKCS8,
                                             serialization.NoEncryption()))  # fmt: skip
    write_atomic(cert_path, cert.public_bytes(serialization.Encoding.PEM))
    return cert_path, key_path


def fingerprint(cert: Path) -> str:
    """The certificate's SHA-256 fingerprint as browsers show it (AB:CD:...)."""
    digest = x509.load_pem_x509_certificate(Path(cert).read_bytes()).fingerprint(hashes.SHA256())
    return ":".join(f"{b:02X}" for b in digest)
