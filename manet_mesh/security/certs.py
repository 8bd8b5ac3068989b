"""A private CA and one certificate per process name, for Zenoh's mutual TLS.

Why: the router's access control (acl.py) knows a session only by the common name of the
certificate it presented, so each node, the router and the launcher get their own key and
certificate, CN = the name, signed by a CA made for the swarm.  Each certificate serves as
both TLS server and client (a node may listen in a peer mesh and connect to a router), and
its SAN lists every host it may be reached at (rustls checks the name connected to).

ECDSA P-256 keys: rustls accepts them (measured, tests/test_security.py) and they are made
in microseconds where RSA 2048 takes tens of milliseconds.

`manet-mesh certs DIR --scenario S [--host H]...` writes them for a scenario's nodes.
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

if TYPE_CHECKING:  # cryptography is imported where certificates are made: `manet-mesh`
    from cryptography import x509  # registers this parser at every start (~0.2 s import)
    from cryptography.hazmat.primitives.asymmetric import ec

CA = "ca"  # file stem of the CA: not a process name
HELPERS = ("router", "launcher")  # names that need a certificate besides the nodes
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")  # a file stem, a CN, a key chunk
BACKDATE = dt.timedelta(minutes=5)  # not-valid-before in the past: clock skew [min]


def check_name(name: str) -> str:
    """`name`, or ValueError naming it: it must be a safe file stem and a CN (at most 64
    characters, RFC 5280) and a Zenoh key chunk (no / * $ # ?)."""
    if not _NAME.fullmatch(name) or name == CA or name.endswith("."):
        raise ValueError(f"certificate name {name!r}: expected 1-64 of A-Z a-z 0-9 . _ - "
                         f"starting with a letter or digit, not {CA!r}")
    return name


class KeyPair(NamedTuple):
    cert: Path  # PEM certificate
    key: Path  # PEM private key (PKCS#8, unencrypted, mode 0600)


@dataclass(frozen=True)
class CertSet:
    """The files of one CA and its certificates."""

    dir: Path
    ca: Path  # ca.pem: every process trusts it
    ca_key: Path | None  # ca.key: only where certificates are made (None if absent)
    pairs: Mapping[str, KeyPair]

    def cert(self, name: str) -> Path:
        return self.pairs[name].cert

    def key(self, name: str) -> Path:
        return self.pairs[name].key

    @classmethod
    def load(cls, directory: Path, names: Sequence[str] | None = None) -> CertSet:
        """The set in `directory`: `names`, or every `<name>.pem` there besides the CA's.
        FileNotFoundError naming every missing file."""
        d = Path(directory)
        if names is None:
            names = sorted(p.stem for p in d.glob("*.pem") if p.stem != CA)
        pairs = {n: KeyPair(d / f"{check_name(n)}.pem", d / f"{n}.key") for n in names}
        wanted = [d / f"{CA}.pem", *(p for kp in pairs.values() for p in kp)]
        missing = [str(p) for p in wanted if not p.is_file()]
        if missing:
            raise FileNotFoundError(f"certificates in {d}: missing {', '.join(missing)}")
        ca_key = d / f"{CA}.key"
        return cls(d, d / f"{CA}.pem", ca_key if ca_key.is_file() else None, pairs)


def _write(path: Path, data: bytes, mode: int) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as fh:
        os.fchmod(fh.fileno(), mode)  # an existing file keeps its mode otherwise
        fh.write(data)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _san(hosts: Sequence[str]) -> x509.SubjectAlternativeName:
    from cryptography import x509

    entries: list[x509.GeneralName] = []
    for h in hosts:
        try:
            entries.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            entries.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(entries)


def make_certs(out_dir: Path, names: Sequence[str],
               hosts: Sequence[str] = ("localhost", "127.0.0.1"), days: int = 30, *,
               force: bool = False) -> CertSet:
    """A new CA and a certificate per name in `out_dir`, valid `days` days [d].
    FileExistsError if a CA is there already (its certificates would stop verifying)
    unless `force`; ValueError naming a bad name or an empty `hosts`."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    for n in names:
        check_name(n)
    if len(set(names)) != len(names) or not hosts or days < 1:
        raise ValueError(f"names {list(names)}, hosts {list(hosts)}, days {days}: expected "
                         "distinct names, at least one host, at least 1 day")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    existing = [p for p in (out / f"{CA}.pem", out / f"{CA}.key") if p.exists()]
    if existing and not force:
        raise FileExistsError(f"{existing[0]}: a CA exists already (--force replaces it)")
    now = dt.datetime.now(dt.UTC)
    start, end = now - BACKDATE, now + dt.timedelta(days=days)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "manet-mesh CA")])
    ca_cert = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
               .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(start).not_valid_after(end)
               .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
               .add_extension(x509.KeyUsage(False, False, False, False, False, True, True,
                                            False, False), critical=True)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()),
                              critical=False)
               .sign(ca_key, hashes.SHA256()))
    _write(out / f"{CA}.key", _key_pem(ca_key), 0o600)
    _write(out / f"{CA}.pem", ca_cert.public_bytes(serialization.Encoding.PEM), 0o644)
    ski = ca_cert.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
    for name in names:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
                .issuer_name(ca_name).public_key(key.public_key())
                .serial_number(x509.random_serial_number())
                .not_valid_before(start).not_valid_after(end)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.KeyUsage(True, False, False, False, False, False, False,
                                             False, False), critical=True)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]),
                               critical=False)
                .add_extension(_san(hosts), critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(
                    ski), critical=False)
                .sign(ca_key, hashes.SHA256()))
        _write(out / f"{name}.key", _key_pem(key), 0o600)
        _write(out / f"{name}.pem", cert.public_bytes(serialization.Encoding.PEM), 0o644)
    return CertSet.load(out, names)


def add_parser(sub: Any) -> None:
    """`manet-mesh certs DIR --scenario S [--host H]... [--days D] [--force]`."""
    p = sub.add_parser("certs", help="a CA and a TLS certificate per node of a scenario, "
                                     "the router and the launcher (mTLS, access control)")
    p.add_argument("dir", help="output directory")
    p.add_argument("--scenario", required=True,
                   help="built-in scenario name or path to a TOML file: one cert per node")
    p.add_argument("--host", action="append", default=[], metavar="H",
                   help="DNS name or IP the processes are reached at (repeatable; default "
                        "localhost and 127.0.0.1)")
    p.add_argument("--days", type=int, default=30, help="validity [days] (default 30)")
    p.add_argument("--force", action="store_true", help="replace an existing CA")
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    from manet_mesh.scenario import load_scenario

    sc = load_scenario(args.scenario)  # ScenarioError: main() reports it as bad input
    names = [*(n.name for n in sc.nodes), *HELPERS]
    try:
        made = make_certs(Path(args.dir), names, args.host or ("localhost", "127.0.0.1"),
                          args.days, force=args.force)
    except (FileExistsError, ValueError) as exc:
        raise SystemExit(f"manet-mesh certs: {exc}") from None
    print(f"CA: {made.ca} (key {made.ca_key}: keep it off the nodes)")
    for name, kp in made.pairs.items():
        print(f"{name}: {kp.cert} {kp.key}")
    return 0
