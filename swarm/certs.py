"""``swarm certs``: a certificate authority and one certificate per node (the ``cryptography`` package).

Layout of a certificate folder: ``ca.crt`` / ``ca.key`` and ``<role>-<id>.crt`` / ``<role>-<id>.key``
per node, the common name being ``<role>-<id>`` (``agent-r1``, ``world-w0``, ``logger-l0``,
``router-z0``, ``monitor-m0``): that name is what the router's access control matches
(``cert_common_names``). Every certificate names ``localhost`` and ``127.0.0.1`` plus the hosts
given, since a TLS client checks that the certificate matches the endpoint's host name. Private
keys are written with mode 0600; nothing is overwritten without ``force``.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from swarm.errors import InputError

if TYPE_CHECKING:  # cryptography is imported where used: it costs start-up time
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import rsa

CERT_ROLES = ("world", "agent", "logger", "router", "monitor")
NODE_IDS = {"world": "w0", "logger": "l0", "router": "z0", "monitor": "m0"}  # the one node of each role
_ID = re.compile(r"^[a-z0-9][a-z0-9_-]{0,31}$")
VALID_DAYS = 365
KEY_BITS = 2048  # RSA: what every TLS stack accepts
DEFAULT_HOSTS = ("localhost", "127.0.0.1")


@dataclass(frozen=True)
class NodeFiles:
    """The three files one node presents: the CA it trusts, its certificate and its key."""

    ca: Path
    cert: Path
    key: Path


def common_name(role: str, ident: str) -> str:
    return f"{role}-{ident}"


def node_files(folder: Path, role: str, ident: str) -> NodeFiles:
    name = common_name(role, ident)
    return NodeFiles(folder / "ca.crt", folder / f"{name}.crt", folder / f"{name}.key")


def _refuse_overwrite(paths: list[Path], force: bool) -> None:
    existing = [str(p) for p in paths if p.exists()]
    if existing and not force:
        raise InputError(f"certs: expected new files (or --force), got existing {', '.join(existing)}")


def _ca_key(folder: Path) -> rsa.RSAPrivateKey:
    """The CA's private key (``swarm certs init`` makes an RSA one)."""
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import rsa

    key = serialization.load_pem_private_key((folder / "ca.key").read_bytes(), password=None)
    if not isinstance(key, rsa.RSAPrivateKey):
        raise InputError(f"{folder / 'ca.key'}: expected the RSA key `swarm certs init` makes, "
                         f"got {type(key).__name__}")
    return key


def _write_key(path: Path, key: rsa.RSAPrivateKey) -> None:
    from cryptography.hazmat.primitives import serialization

    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)  # never readable by others
    with os.fdopen(fd, "wb") as f:
        f.write(pem)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    from cryptography.hazmat.primitives import serialization

    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def init_ca(folder: Path, name: str = "swarm", force: bool = False) -> NodeFiles:
    """A new self-signed CA in ``folder`` (``ca.crt``, ``ca.key``)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import NameOID

    folder.mkdir(parents=True, exist_ok=True)
    crt, key_path = folder / "ca.crt", folder / "ca.key"
    _refuse_overwrite([crt, key_path], force)
    key = rsa.generate_private_key(public_exponent=65537, key_size=KEY_BITS)
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"{name} CA")])
    now = dt.datetime.now(dt.UTC)
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=VALID_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
            .sign(key, hashes.SHA256()))
    _write_key(key_path, key)
    _write_cert(crt, cert)
    return NodeFiles(crt, crt, key_path)


def issue(folder: Path, role: str, ident: str, hosts: tuple[str, ...] = (), force: bool = False) -> NodeFiles:
    """A certificate for node ``<role>-<ident>`` signed by the CA in ``folder``."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    if role not in CERT_ROLES:
        raise InputError(f"ROLE: expected one of {', '.join(CERT_ROLES)}, got {role!r}")
    if not _ID.match(ident):
        raise InputError(f"ID: expected a node id like r1 or w0 ([a-z0-9_-], up to 32), got {ident!r}")
    if not (folder / "ca.crt").exists() or not (folder / "ca.key").exists():
        raise InputError(f"DIR: expected a CA made by `swarm certs init`, got {str(folder)!r} without ca.crt/ca.key")
    files = node_files(folder, role, ident)
    _refuse_overwrite([files.cert, files.key], force)
    ca_key = _ca_key(folder)
    ca = x509.load_pem_x509_certificate((folder / "ca.crt").read_bytes())
    key = rsa.generate_private_key(public_exponent=65537, key_size=KEY_BITS)
    names: list[x509.GeneralName] = []
    for h in dict.fromkeys((*DEFAULT_HOSTS, *hosts)):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    now = dt.datetime.now(dt.UTC)
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name(role, ident))]))
            .issuer_name(ca.subject).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=VALID_DAYS))
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .sign(ca_key, hashes.SHA256()))
    _write_key(files.key, key)
    _write_cert(files.cert, cert)
    return files


REVOKED_FILE = "revoked.json"  # the common names (and serials) refused, read by routers at start
CRL_FILE = "ca.crl"  # the same serials as a CRL signed by the CA, for standard TLS tooling
CRL_DAYS = 30


def revoke(folder: Path, role: str, ident: str) -> list[dict[str, str]]:
    """Revoke node ``<role>-<ident>``'s certificate: add it to ``revoked.json`` and re-sign
    ``ca.crl``; returns every revocation so far. A router started (or restarted) with this folder
    refuses the name: zenoh's ACL matches common names, so revoking refuses the node's id, not
    one certificate (re-admit it by issuing another id)."""
    import json

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization

    files = node_files(folder, role, ident)
    if not files.cert.exists() or not (folder / "ca.key").exists():
        raise InputError(f"ROLE ID: expected a certificate {str(files.cert)!r} issued by {str(folder)!r}'s CA, "
                         "got no such file")
    cert = x509.load_pem_x509_certificate(files.cert.read_bytes())
    path = folder / REVOKED_FILE
    entries: list[dict[str, str]] = json.loads(path.read_text()) if path.exists() else []
    now = dt.datetime.now(dt.UTC)
    if not any(e["serial"] == f"{cert.serial_number:x}" for e in entries):
        entries.append({"common_name": common_name(role, ident), "serial": f"{cert.serial_number:x}",
                        "revoked_at": now.isoformat(timespec="seconds")})
    ca_key = _ca_key(folder)
    ca = x509.load_pem_x509_certificate((folder / "ca.crt").read_bytes())
    crl = (x509.CertificateRevocationListBuilder().issuer_name(ca.subject).last_update(now)
           .next_update(now + dt.timedelta(days=CRL_DAYS)))
    for e in entries:
        crl = crl.add_revoked_certificate(x509.RevokedCertificateBuilder().serial_number(int(e["serial"], 16))
                                          .revocation_date(dt.datetime.fromisoformat(e["revoked_at"])).build())
    signed = crl.sign(ca_key, hashes.SHA256())
    (folder / CRL_FILE).write_bytes(signed.public_bytes(serialization.Encoding.PEM))
    path.write_text(json.dumps(entries, indent=1) + "\n")
    return entries


def revoked_names(folder: Path) -> set[str]:
    """The common names revoked in a certificate folder (none without ``revoked.json``)."""
    import json

    path = folder / REVOKED_FILE
    if not path.exists():
        return set()
    try:
        return {str(e["common_name"]) for e in json.loads(path.read_text())}
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{path}: expected the list `swarm certs revoke` writes, "
                         f"got unreadable JSON ({exc})") from None


def revoked_robots(files: NodeFiles | None) -> set[str]:
    """The robots whose agent certificates are revoked, from a node's own certificate folder (a
    secure run's world and agents stop waiting for them: the router refuses them)."""
    if files is None:
        return set()
    return {n.removeprefix("agent-") for n in revoked_names(files.ca.parent) if n.startswith("agent-")}


def issue_run(folder: Path, robots: list[str], name: str) -> None:
    """Everything a local secure run needs: a CA and every node's certificate."""
    init_ca(folder, name, force=True)
    for role, ident in NODE_IDS.items():
        issue(folder, role, ident, force=True)
    for rid in robots:
        issue(folder, "agent", rid, force=True)
