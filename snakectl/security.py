"""The secure Zenoh profile: a certificate authority, one certificate per role, and the
Zenoh configuration of each role (``snakectl security init DIR``).

Roles and what the profile lets each do on ``snake/<robot>/...`` (the rules live in the
templates ``config/zenoh/<role>.json5``, which this module fills in):

- ``daemon`` — the only one that declares the ``plan``/``cmd``/``description`` queryables,
  answers them, publishes ``status``/``joints`` and the ``alive`` token; it listens, with
  mutual TLS.
- ``planner`` — may query ``plan`` and ``description``; reads ``status``.
- ``operator`` — may query ``cmd``, ``plan`` and ``description``; reads ``status``,
  ``joints``, ``pose``.
- ``pose`` — the pose source (motion capture, or ``snakectl sim robot``): may publish ``pose``.
- ``monitor`` — may subscribe to ``pose``, ``status``, ``joints``; nothing else.

Everything else is denied (``default_permission: deny``), in both directions, on both ends:
the daemon's rules refuse what a client sends that its role may not send; each client's
rules accept replies, publications and queryables on the robot's keys only from a peer
holding the daemon's certificate, so a process with another certificate that listens where
the client connects cannot answer it. A process without a certificate signed by the CA
does not get past the TLS handshake.

Certificates are ECDSA P-256, signed by the CA made here. The daemon's certificate names
the hosts clients connect to (``localhost``, ``127.0.0.1`` and any ``--host``), and it is
the only one good for a TLS server; the others are good only for TLS clients. Private keys
are written 0600, the directory 0700; the CA's key stays in ``DIR/ca/`` to issue more
certificates later and should be moved off the robot.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from gaits.errors import ConfigError

if TYPE_CHECKING:
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec

__all__ = [
    "CN_PREFIX",
    "DEFAULT_TLS_ENDPOINT",
    "ROLES",
    "Issued",
    "SecuritySetup",
    "common_name",
    "endpoint_hosts",
    "general_name",
    "init_security",
    "issue_certificate",
    "make_ca",
    "render_role_config",
    "server_hosts",
    "write_ca",
    "write_file",
]

#: roles, in the order ``security init`` writes them, with what each is for
ROLES: dict[str, str] = {
    "daemon": "the onboard daemon: answers plan and cmd, publishes status and joints",
    "planner": "uploads plans (queries plan)",
    "operator": "commands the robot (queries cmd and plan)",
    "pose": "the pose source (publishes pose)",
    "monitor": "reads pose, status and joints",
}
#: certificate common names are CN_PREFIX + role; the access-control rules match on them
CN_PREFIX = "snakectl-"
#: where the daemon listens in the secure profile, and where the other roles connect
DEFAULT_TLS_ENDPOINT = "tls/127.0.0.1:7447"
#: where the templates of the role configurations live
TEMPLATES = Path(__file__).resolve().parent.parent / "config" / "zenoh"
_HOST = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9.-]{0,252})$")


def common_name(role: str) -> str:
    """The certificate common name of ``role`` (what the rules match)."""
    if role not in ROLES:
        raise ConfigError("role", role, "unknown (known: " + ", ".join(ROLES) + ")")
    return CN_PREFIX + role


@dataclass(frozen=True)
class Issued:
    """A key and its certificate, as PEM bytes."""

    key_pem: bytes
    cert_pem: bytes


def _name(cn: str) -> x509.Name:
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "snakectl"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def make_ca(cn: str = "snakectl CA", days: int = 3650,
            now: dt.datetime | None = None) -> Issued:
    """A self-signed certificate authority (may sign end certificates only)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec

    now = now or dt.datetime.now(dt.UTC)
    key = ec.generate_private_key(ec.SECP256R1())
    name = _name(cn)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True,
                                         crl_sign=True, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                           critical=False)
            .sign(key, hashes.SHA256()))
    from cryptography.hazmat.primitives import serialization
    return Issued(_key_pem(key), cert.public_bytes(serialization.Encoding.PEM))


def issue_certificate(ca: Issued, cn: str, *, server_names: Sequence[str] = (),
                      days: int = 825, now: dt.datetime | None = None) -> Issued:
    """A certificate for ``cn`` signed by ``ca``. With ``server_names`` (host names or IP
    addresses) it is good for a TLS server at those names and for a TLS client; without,
    for a TLS client only.

    Raises:
        ConfigError: a server name that is neither an IP address nor a host name.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec, rsa
    from cryptography.x509.oid import ExtendedKeyUsageOID

    now = now or dt.datetime.now(dt.UTC)
    ca_key = serialization.load_pem_private_key(ca.key_pem, None)
    ca_cert = x509.load_pem_x509_certificate(ca.cert_pem)
    ca_public = ca_cert.public_key()
    # the keys that sign a certificate with SHA-256 (make_ca's is an EC key; DSA, the
    # other, is deprecated by cryptography)
    if not isinstance(ca_key, ec.EllipticCurvePrivateKey | rsa.RSAPrivateKey):
        raise ConfigError("ca_key", type(ca_key).__name__, "must be an EC or RSA key")
    if not isinstance(ca_public, ec.EllipticCurvePublicKey | rsa.RSAPublicKey):
        raise ConfigError("ca_cert", type(ca_public).__name__, "must hold an EC or RSA key")
    key = ec.generate_private_key(ec.SECP256R1())
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    b = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(ca_cert.subject)
         .public_key(key.public_key()).serial_number(x509.random_serial_number())
         .not_valid_before(now - dt.timedelta(minutes=5))
         .not_valid_after(now + dt.timedelta(days=days))
         .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
         .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False,
                                      crl_sign=False, content_commitment=False,
                                      key_encipherment=False, data_encipherment=False,
                                      key_agreement=False, encipher_only=False,
                                      decipher_only=False), critical=True)
         .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_public),
                        critical=False))
    if server_names:
        usages.append(ExtendedKeyUsageOID.SERVER_AUTH)
        b = b.add_extension(x509.SubjectAlternativeName(
            [general_name(n) for n in server_names]), critical=False)
    b = b.add_extension(x509.ExtendedKeyUsage(usages), critical=False)
    cert = b.sign(ca_key, hashes.SHA256())
    return Issued(_key_pem(key), cert.public_bytes(serialization.Encoding.PEM))


def general_name(name: str) -> x509.GeneralName:
    """``name`` as a subject alternative name: an IP address or a DNS name.

    Raises:
        ConfigError: neither.
    """
    from cryptography import x509

    try:
        return x509.IPAddress(ipaddress.ip_address(name))
    except ValueError:
        pass
    if not _HOST.match(name):
        raise ConfigError("--host", name, "must be a host name or an IP address")
    return x509.DNSName(name)


def render_role_config(role: str, *, directory: Path, robot: str, endpoint: str,
                       templates: Path = TEMPLATES) -> str:
    """The Zenoh configuration (JSON5) of ``role``: the template with the certificate
    directory, the robot's name and the daemon's endpoint filled in.

    Raises:
        ConfigError: an unknown role, a missing template, a robot name or endpoint that
            cannot go into a key expression or an endpoint.
    """
    from drivers.zenoh_config import check_endpoint, check_robot_name

    common_name(role)
    check_robot_name(robot)
    check_endpoint("endpoint", endpoint)
    if not endpoint.startswith("tls/"):
        raise ConfigError("--endpoint", endpoint, "must be a tls/ endpoint (mutual TLS)")
    path = templates / f"{role}.json5"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError("template", str(path), f"cannot be read ({exc.strerror})") from None
    directory = directory.resolve()
    for k, v in {"@DIR@": str(directory), "@ROBOT@": robot, "@ENDPOINT@": endpoint}.items():
        if '"' in v or "\\" in v:
            raise ConfigError(k.strip("@").lower(), v, "must not contain quotes or backslashes")
        text = text.replace(k, v)
    return text


@dataclass(frozen=True)
class SecuritySetup:
    """What :func:`init_security` wrote: the CA certificate and, by role, the certificate,
    the key and the Zenoh configuration."""

    directory: Path
    ca_cert: Path
    ca_key: Path
    certs: dict[str, Path]
    keys: dict[str, Path]
    configs: dict[str, Path]

    def to_mapping(self) -> dict[str, object]:
        return {"directory": str(self.directory), "ca_certificate": str(self.ca_cert),
                "ca_key": str(self.ca_key),
                "roles": {r: {"common_name": common_name(r), "certificate": str(self.certs[r]),
                              "key": str(self.keys[r]), "zenoh_config": str(self.configs[r])}
                          for r in self.certs}}


def write_file(path: Path, data: bytes, mode: int) -> None:
    """Write ``data`` to ``path`` created with ``mode`` (a key is never readable by others,
    not even for a moment)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, mode)


def server_hosts(hosts: Iterable[str], endpoint: str, connect: str) -> list[str]:
    """The names a server certificate holds: localhost, 127.0.0.1, ``hosts`` and the hosts
    of both endpoints, once each, in that order; each checked as a subject alternative name.
    """
    out = list(dict.fromkeys(["localhost", "127.0.0.1", *hosts,
                              *endpoint_hosts(endpoint), *endpoint_hosts(connect)]))
    for h in out:
        general_name(h)
    return out


def write_ca(directory: Path, days: int, force: bool) -> Issued:
    """Make ``directory`` (0700) and a new CA in ``directory/ca`` (key 0600, certificate
    0644), valid at least ten years; refused where a CA is there unless ``force``."""
    ca_dir = directory / "ca"
    if (ca_dir / "ca.pem").exists() and not force:
        raise ConfigError("DIR", str(directory), "already holds a CA (ca/ca.pem); give "
                          "--force to replace every certificate and key in it")
    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        os.chmod(directory, 0o700)
        ca_dir.mkdir(mode=0o700, exist_ok=True)
    except OSError as exc:
        raise ConfigError("DIR", str(directory), f"cannot be made ({exc.strerror})") from None
    ca = make_ca(days=max(days, 3650))
    write_file(ca_dir / "ca.key", ca.key_pem, 0o600)
    write_file(ca_dir / "ca.pem", ca.cert_pem, 0o644)
    return ca


def init_security(directory: Path, *, robot: str, endpoint: str = DEFAULT_TLS_ENDPOINT,
                  connect: str | None = None, hosts: Iterable[str] = (), days: int = 825,
                  force: bool = False, daemon_group: str | None = None,
                  templates: Path = TEMPLATES) -> SecuritySetup:
    """Write the CA, a certificate and key per role, and each role's Zenoh configuration
    into ``directory`` (made 0700): ``ca/ca.pem``, ``ca/ca.key``, ``<role>/cert.pem``,
    ``<role>/key.pem``, ``<role>.json5``. The daemon listens at ``endpoint``; the other
    roles connect to ``connect`` (default: ``endpoint``), whose host the daemon's
    certificate names, as it names ``localhost``, ``127.0.0.1`` and ``hosts``.
    ``daemon_group``: the group the daemon's service runs as (``snakectl``); the daemon's
    key, its configuration and the CA certificate are made readable by it, and nothing else
    (the CA's key and the other roles' keys stay the owner's).

    Raises:
        ConfigError: ``directory`` already holds a set-up and ``force`` is not given, cannot
            be made, or a bad host, robot name, endpoint or day count.
    """
    if not 1 <= days <= 36500:
        raise ConfigError("--days", days, "must lie in [1, 36500]")
    gid = _group_id(daemon_group) if daemon_group is not None else None
    connect = connect or endpoint
    hosts = server_hosts(hosts, endpoint, connect)
    # every configuration first: nothing is written if one cannot be made
    configs = {r: render_role_config(r, directory=directory, robot=robot,
                                     endpoint=endpoint if r == "daemon" else connect,
                                     templates=templates) for r in ROLES}
    ca = write_ca(directory, days, force)
    ca_dir = directory / "ca"
    certs, keys_, paths = {}, {}, {}
    for role in ROLES:
        issued = issue_certificate(ca, common_name(role), days=days,
                                   server_names=hosts if role == "daemon" else ())
        d = directory / role
        d.mkdir(mode=0o700, exist_ok=True)
        write_file(d / "key.pem", issued.key_pem, 0o600)
        write_file(d / "cert.pem", issued.cert_pem, 0o644)
        write_file(directory / f"{role}.json5", configs[role].encode("utf-8"), 0o644)
        certs[role], keys_[role], paths[role] = d / "cert.pem", d / "key.pem", \
            directory / f"{role}.json5"
    if gid is not None:  # the daemon's service user reads its own files and the CA's cert
        for path, mode in ((directory, 0o750), (ca_dir, 0o750), (directory / "daemon", 0o750),
                           (keys_["daemon"], 0o640)):
            os.chown(path, -1, gid)
            os.chmod(path, mode)
    return SecuritySetup(directory, ca_dir / "ca.pem", ca_dir / "ca.key", certs, keys_, paths)


def _group_id(name: str) -> int:
    import grp

    try:
        return grp.getgrnam(name).gr_gid
    except KeyError:
        raise ConfigError("--daemon-group", name, "no such group (make the service's user "
                          "first: useradd --system snakectl)") from None


def endpoint_hosts(endpoint: str) -> list[str]:
    """The host of ``tls/HOST:PORT`` (to be named in the daemon's certificate)."""
    addr = endpoint.split("/", 1)[1].split("#", 1)[0]
    host = addr.rsplit(":", 1)[0].strip("[]")
    return [host] if host and host not in ("0.0.0.0", "::") else []
