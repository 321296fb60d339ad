"""TLS between the hosts of a run (``pherocom swarm --tls``): a CA made for the run, the router's
certificate and one client certificate per zenoh user (transport/acl.py's roles), and the zenoh
settings that use them (mutual TLS, the router's name checked on connect).

The CA's private key and the router's live only in the launcher's memory (the router's reaches
zenoh as base64 config values, never a file); a member's certificate, key and the CA certificate
ride in its own 0600 credential or join file (transport/credentials.py). Keys are ECDSA P-256,
certificates last ``VALID_DAYS`` from an hour before they are made (clocks of other hosts may lag).

>>> ca = RunCA.create("demo-1d60b9")
>>> router = ca.router(listen_names(["tls/10.0.0.1:7447"]))
>>> router.names
('10.0.0.1', '127.0.0.1', 'localhost')
>>> sorted(san(router.cert)), common_name(router.cert)
(['10.0.0.1', '127.0.0.1', 'localhost'], 'pherocom router (run demo-1d60b9)')
>>> robot = ca.member("robot-3")
>>> common_name(robot.cert), issued_by(robot.cert, ca.cert), issued_by(robot.cert, RunCA.create("other").cert)
('robot-3', True, False)
>>> MemberTls.from_json(robot.as_json(), "robot-3") == robot
True
>>> sorted(k.rsplit("/", 1)[1] for k in member_settings(robot))
['connect_certificate_base64', 'connect_private_key_base64', 'enable_mtls', 'root_ca_certificate_base64', 'verify_name_on_connect']
>>> robot  # a private key is never printed
MemberTls(user='robot-3')
"""

from __future__ import annotations

import base64
import datetime as dt
import ipaddress
import json
import re
import secrets
import socket
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

VALID_DAYS = 30
_PREFIX = "transport/link/tls/"


class TlsError(ValueError):
    """TLS material that is missing or malformed."""


@dataclass(frozen=True)
class MemberTls:
    """What one zenoh user of a run holds: the run's CA certificate (to check the router) and its
    own client certificate and private key (PEM text), for mutual TLS."""

    user: str
    ca: str = field(repr=False)
    cert: str = field(repr=False)
    key: str = field(repr=False)

    def as_json(self) -> dict:
        return {"ca": self.ca, "cert": self.cert, "key": self.key}

    @classmethod
    def from_json(cls, d, user: str = "") -> MemberTls:
        """From a credential file's ``tls`` field; TlsError if it is not three PEM texts."""
        if not (isinstance(d, Mapping) and all(isinstance(d.get(k), str) and "-----BEGIN " in d[k]
                                               for k in ("ca", "cert", "key"))):
            raise TlsError("the tls field is not {ca, cert, key} PEM texts")
        return cls(user, d["ca"], d["cert"], d["key"])


@dataclass(frozen=True)
class RouterTls:
    """The router's certificate for ``names`` (its addresses) and its key: launcher memory only."""

    names: tuple[str, ...]
    ca: str = field(repr=False)
    cert: str = field(repr=False)
    key: str = field(repr=False)


@dataclass(frozen=True)
class RunCA:
    """A certificate authority for one run; ``RunCA.create`` makes a fresh key pair."""

    run: str
    cert: str = field(repr=False)  # PEM
    _key: object = field(repr=False, compare=False)  # cryptography's private key object, never serialised

    @classmethod
    def create(cls, run: str) -> RunCA:
        from cryptography import x509
        from cryptography.x509.oid import NameOID

        key = _new_key()
        name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"pherocom run CA ({run})")])
        b = (_builder(name, name, key.public_key())
             .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
             .add_extension(_key_usage(cert_sign=True), critical=True))
        return cls(run, _sign(b, key), key)

    def _issue(self, cn: str, key, extensions: list) -> str:
        from cryptography import x509
        from cryptography.x509.oid import NameOID

        ca = x509.load_pem_x509_certificate(self.cert.encode())
        b = (_builder(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)]), ca.subject, key.public_key())
             .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
             .add_extension(_key_usage(), critical=True)
             .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(self._key.public_key()), critical=False))
        for ext in extensions:
            b = b.add_extension(ext, critical=False)
        return _sign(b, self._key)

    def member(self, user: str) -> MemberTls:
        """A client certificate (common name ``user``) for one zenoh user of the run."""
        from cryptography import x509
        from cryptography.x509.oid import ExtendedKeyUsageOID

        key = _new_key()
        cert = self._issue(user, key, [x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH])])
        return MemberTls(user, self.cert, cert, _key_pem(key))

    def router(self, names: Iterable[str]) -> RouterTls:
        """The router's server certificate: every name (IP addresses as such) in its subjectAltName,
        since members check the address they dial against it."""
        from cryptography import x509
        from cryptography.x509.oid import ExtendedKeyUsageOID

        names = tuple(dict.fromkeys(names))
        if not names:
            raise TlsError("the router's certificate needs at least one name")
        alt = []
        for n in names:
            try:
                alt.append(x509.IPAddress(ipaddress.ip_address(n)))
            except ValueError:
                alt.append(x509.DNSName(n))
        key = _new_key()
        cert = self._issue(f"pherocom router (run {self.run})", key,
                           [x509.SubjectAlternativeName(alt), x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH])])
        return RouterTls(names, self.cert, cert, _key_pem(key))


def _new_key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key) -> str:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption()).decode()


def _key_usage(cert_sign: bool = False):
    from cryptography import x509

    return x509.KeyUsage(digital_signature=not cert_sign, content_commitment=False, key_encipherment=False,
                         data_encipherment=False, key_agreement=False, key_cert_sign=cert_sign, crl_sign=cert_sign,
                         encipher_only=False, decipher_only=False)


def _builder(subject, issuer, public_key):
    from cryptography import x509

    now = dt.datetime.now(dt.timezone.utc)
    return (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer).public_key(public_key)
            .serial_number(int.from_bytes(secrets.token_bytes(16), "big") >> 1)
            .not_valid_before(now - dt.timedelta(hours=1)).not_valid_after(now + dt.timedelta(days=VALID_DAYS))
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(public_key), critical=False))


def _sign(builder, key) -> str:
    from cryptography.hazmat.primitives import hashes, serialization

    return builder.sign(key, hashes.SHA256()).public_bytes(serialization.Encoding.PEM).decode()


# -- reading certificates (tests, checks) --------------------------------------------------------
def _load(pem: str):
    from cryptography import x509

    return x509.load_pem_x509_certificate(pem.encode())


def issued_by(cert: str, ca: str) -> bool:
    """Whether ``cert`` (PEM) carries a valid signature of the CA certificate ``ca``."""
    try:
        _load(cert).verify_directly_issued_by(_load(ca))
        return True
    except Exception:  # noqa: BLE001 - InvalidSignature, a foreign issuer name, another key type
        return False


def san(cert: str) -> list[str]:
    """The subjectAltName entries of a certificate, as text."""
    from cryptography import x509

    try:
        ext = _load(cert).extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return []
    return [str(v) for v in ext.get_values_for_type(x509.IPAddress)] + ext.get_values_for_type(x509.DNSName)


def common_name(cert: str) -> str:
    from cryptography.x509.oid import NameOID

    return _load(cert).subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value


# -- the names in the router's certificate -----------------------------------------------------------
def endpoint_host(endpoint: str) -> str:
    """The host of a ``proto/HOST:PORT`` endpoint (brackets of an IPv6 address dropped).

    >>> endpoint_host("tls/10.0.0.1:7447"), endpoint_host("tcp/[::1]:7447?x=1"), endpoint_host("tls/box.lan:1")
    ('10.0.0.1', '::1', 'box.lan')
    """
    m = re.fullmatch(r"[a-z]+/(?:\[([^\]]+)\]|([^:/?#]+)):\d+(?:[?#].*)?", endpoint)
    if not m:
        raise TlsError(f"not a HOST:PORT endpoint: {endpoint}")
    return m.group(1) or m.group(2)


def listen_names(listen: Iterable[str]) -> tuple[str, ...]:
    """What members may dial to reach a router listening on ``listen``: each endpoint's host (for
    a wildcard, this host's name and interface addresses), and always 127.0.0.1 and localhost (the
    launcher's own children dial loopback)."""
    names: list[str] = []
    for ep in listen:
        h = endpoint_host(ep)
        if h in ("0.0.0.0", "::"):
            names += [socket.gethostname(), *local_addresses()] + (["::1"] if h == "::" else [])
        else:
            names.append(h)
    return tuple(dict.fromkeys([*names, "127.0.0.1", "localhost"]))


def local_addresses() -> list[str]:
    """This host's IPv4 interface addresses (Linux ioctl SIOCGIFADDR; [] where that fails)."""
    import fcntl
    import struct

    out = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _i, name in socket.if_nameindex():
            try:
                r = fcntl.ioctl(s.fileno(), 0x8915, struct.pack("256s", name.encode()[:15]))
                out.append(socket.inet_ntoa(r[20:24]))
            except OSError:
                continue
    return out


# -- zenoh settings ------------------------------------------------------------------------------
def _b64(pem: str) -> str:
    return base64.b64encode(pem.encode()).decode()


def router_settings(r: RouterTls) -> dict[str, object]:
    """The router's TLS settings: its certificate and key, and members' certificates required
    (mutual TLS) and checked against the run's CA."""
    return {_PREFIX + "root_ca_certificate_base64": _b64(r.ca), _PREFIX + "listen_certificate_base64": _b64(r.cert),
            _PREFIX + "listen_private_key_base64": _b64(r.key), _PREFIX + "enable_mtls": True}


def member_settings(m: MemberTls) -> dict[str, object]:
    """A member's TLS settings: the run's CA to check the router (and its name: the address dialled
    must be in the router's certificate), and its own client certificate and key."""
    return {_PREFIX + "root_ca_certificate_base64": _b64(m.ca), _PREFIX + "connect_certificate_base64": _b64(m.cert),
            _PREFIX + "connect_private_key_base64": _b64(m.key), _PREFIX + "enable_mtls": True,
            _PREFIX + "verify_name_on_connect": True}


def apply(conf, settings: Mapping[str, object]) -> None:
    """Insert settings into a zenoh.Config."""
    for k, v in settings.items():
        conf.insert_json5(k, json.dumps(v))
