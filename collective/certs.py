"""A team's certificates and its TLS + access-control Zenoh configs (``collective certs``).

``collective certs --team T --robots r1,r2,r3 --out DIR`` makes a team CA and one
certificate per robot (common name = the robot's id), plus one each for the team's
services: ``router`` (a Zenoh router that relays the team across networks), ``world``
(the simulated bodies' server) and ``monitor`` (watch/record: read only). Next to
each certificate it writes that identity's Zenoh JSON5 config, which a robot's TOML
points at with ``[zenoh] config_file = ".../zenoh.json5"``::

    DIR/ca.pem            the team CA's certificate (goes on every robot)
    DIR/ca.key            the team CA's private key: keep it offline, it mints team members
    DIR/<id>/ca.pem       a copy of the CA certificate
    DIR/<id>/cert.pem     <id>'s certificate (CN = <id>, signed by the team CA)
    DIR/<id>/key.pem      <id>'s private key (mode 0600)
    DIR/<id>/zenoh.json5  <id>'s Zenoh config: TLS only, mutual authentication, the team's ACL

The configs (keys verified against zenoh 1.x's DEFAULT_CONFIG.json5 and the ACL and
TLS pages of its manual; see :func:`zenoh_config`):

* ``transport/link/protocols = ["tls"]``: no plain TCP/UDP link is opened or accepted;
* ``transport/link/tls``: the team CA as ``root_ca_certificate``, the identity's
  certificate and key for both sides of a link (``listen_*`` and ``connect_*``),
  ``enable_mtls`` so a listener demands a client certificate signed by the team CA. A peer
  without one gets no link at all. ``verify_name_on_connect`` is off: robots reach each
  other at addresses nobody knows when the certificates are made (gossip, DHCP, a PAN);
  who may do what is decided by the certificate's common name, not by its address;
* ``access_control`` (default deny), subjects by ``cert_common_names``, ingress rules:
  everyone in the team may subscribe, query the boards and watch liveliness on
  ``collective/T/**``; robot R may put, delete and declare liveliness only under
  ``collective/T/R/**``, and query only its own body (``collective/T/R/body/**``);
  robots answer board queries (``collective/T/*/bb/**``: a teammate's copy of anyone's
  entry is an answer); the token travels on its sender's own ``ring`` key, so no robot
  needs to write anywhere but its own part; only ``world`` serves and answers
  ``collective/T/*/body/**``; the
  ``router`` relays for everyone (it enforces the same rules on what it receives);
  ``monitor`` only reads. Egress is allowed to team members on ``collective/T/**``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

from collective.blackboard import ID_PATTERN
from collective.transport.config import ConfigError, check_endpoint
from collective.transport.keys import TeamKeys

#: Team services that get a certificate besides the robots.
SERVICES = ("router", "world", "monitor")
#: Every message type zenoh 1.x's access control knows (DEFAULT_CONFIG.json5).
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")
DEFAULT_DAYS = 3650
DEFAULT_PORT = 7447


class CertError(ConfigError):
    """Certificates cannot be made as asked (bad ids, an output directory in use, ...)."""


@dataclass(frozen=True)
class IdentityFiles:
    """One identity's files (a robot's or a service's)."""

    name: str
    dir: Path
    ca: Path
    cert: Path
    key: Path
    config: Path


@dataclass(frozen=True)
class TeamCerts:
    """What :func:`make_team_certs` wrote."""

    team: str
    robots: tuple[str, ...]
    out_dir: Path
    ca_cert: Path
    ca_key: Path
    identities: dict[str, IdentityFiles] = field(default_factory=dict)

    def __getitem__(self, name: str) -> IdentityFiles:
        return self.identities[name]


# -- checks ------------------------------------------------------------------------------------
def parse_robots(text: str | Sequence[str]) -> list[str]:
    """``"r1,r2,r3"`` (or a list) as checked robot ids."""
    items = [s.strip() for s in text.split(",")] if isinstance(text, str) else [str(s).strip() for s in text]
    if not items or items == [""]:
        raise CertError("no robots given (e.g. --robots r1,r2,r3)")
    for r in items:
        if not r:
            raise CertError(f"an empty robot id in {text!r}")
        if not ID_PATTERN.fullmatch(r):
            raise CertError(f"robot id {r!r} must be 1-32 of lower-case letters, digits, _ and -")
        if r in SERVICES:
            raise CertError(f"robot id {r!r} is taken by a team service ({', '.join(SERVICES)})")
    dup = sorted({r for r in items if items.count(r) > 1})
    if dup:
        raise CertError(f"robot ids repeat: {', '.join(dup)}")
    return items


def _check_team(team: str) -> str:
    if not isinstance(team, str) or not ID_PATTERN.fullmatch(team):
        raise CertError(f"team name {team!r} must be 1-32 of lower-case letters, digits, _ and -")
    return team


def _check_endpoints(endpoints: Iterable[str], what: str) -> list[str]:
    out = []
    for e in endpoints:
        if not isinstance(e, str) or not e.startswith("tls/") or len(e) <= 4:
            raise CertError(f"{what} endpoint {e!r} must be a TLS endpoint, e.g. tls/192.168.1.10:{DEFAULT_PORT}: "
                            "these configs refuse every other protocol")
        try:
            out.append(check_endpoint(e, what))
        except ConfigError as err:  # zenoh would take the file and fail on it later, where it runs
            raise CertError(str(err)) from None
    return out


# -- the X.509 part ------------------------------------------------------------------------------
def _name(common_name: str, team: str):
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "collective"),
                      x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, team),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _make_ca(team: str, days: int):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec

    key = ec.generate_private_key(ec.SECP256R1())
    now = dt.datetime.now(dt.timezone.utc)
    name = _name(f"collective {team} team CA", team)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(hours=1)).not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                         crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    return key, cert


def _make_leaf(name: str, team: str, ca_key, ca_cert, days: int):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID

    key = ec.generate_private_key(ec.SECP256R1())
    now = dt.datetime.now(dt.timezone.utc)
    ski = ca_cert.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
    cert = (x509.CertificateBuilder().subject_name(_name(name, team)).issuer_name(ca_cert.subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(hours=1))
            .not_valid_after(min(now + dt.timedelta(days=days), ca_cert.not_valid_after_utc))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=False,
                                         crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
            # Every robot both listens and connects: it is a TLS server and a TLS client.
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName([x509.DNSName(name)]), critical=False)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ski), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return key, cert


def _pem_cert(cert) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return cert.public_bytes(serialization.Encoding.PEM)


def _pem_key(key) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _write(path: Path, data: bytes, private: bool = False) -> None:
    if private:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(path, 0o600)  # also when the file was there before
    else:
        path.write_bytes(data)


# -- the Zenoh part ------------------------------------------------------------------------------
def team_acl(team: str, robots: Sequence[str], services: Sequence[str] = SERVICES) -> dict:
    """The team's ``access_control`` section (the same in every member's config).

    Rules are ingress rules, checked by whoever receives a message against the common
    name of the certificate its sender's link presented, so a robot cannot speak for
    another even with a config of its own making. Key expressions follow zenoh's ACL
    matching: a rule applies when its key expression includes the message's.
    """
    _check_team(team)
    robots = list(robots)
    keys = TeamKeys(team)
    readers = robots + [s for s in ("world", "monitor") if s in services]
    everyone = robots + list(services)
    rules = [
        {"id": "team-read", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
         "key_exprs": [keys.everything()]},
        {"id": "team-query-boards", "permission": "allow", "flows": ["ingress"],
         "messages": ["query"], "key_exprs": [keys.board("*")]},
        {"id": "team-answer-boards", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_queryable", "reply"], "key_exprs": [keys.board("*")]},
        {"id": "team-egress", "permission": "allow", "flows": ["egress"],
         "messages": list(ALL_MESSAGES), "key_exprs": [keys.everything()]},
    ]
    subjects = [{"id": f"cn-{n}", "cert_common_names": [n]} for n in everyone]
    policies = [
        {"id": "readers", "rules": ["team-read", "team-query-boards"], "subjects": [f"cn-{n}" for n in readers]},
        {"id": "robots", "rules": ["team-answer-boards"], "subjects": [f"cn-{n}" for n in robots]},
        {"id": "egress", "rules": ["team-egress"], "subjects": [f"cn-{n}" for n in everyone]},
    ]
    for r in robots:
        rules.append({"id": f"own-{r}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["put", "delete", "liveliness_token"], "key_exprs": [keys.robot(r)]})
        rules.append({"id": f"own-body-{r}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["query"], "key_exprs": [keys.body(r)]})
        policies.append({"id": f"robot-{r}", "rules": [f"own-{r}", f"own-body-{r}"], "subjects": [f"cn-{r}"]})
    if "world" in services:
        rules.append({"id": "world-bodies", "permission": "allow", "flows": ["ingress"],
                      "messages": ["declare_queryable", "reply"], "key_exprs": [keys.body("*")]})
        policies.append({"id": "world", "rules": ["world-bodies"], "subjects": ["cn-world"]})
    if "router" in services:
        rules.append({"id": "relay", "permission": "allow", "flows": ["ingress"],
                      "messages": list(ALL_MESSAGES), "key_exprs": [keys.everything()]})
        policies.append({"id": "router", "rules": ["relay"], "subjects": ["cn-router"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def zenoh_config(identity: IdentityFiles | dict[str, Path], team: str, robots: Sequence[str], *,
                 mode: str = "peer", listen: Sequence[str] = (), connect: Sequence[str] = (),
                 lease_ms: int = 1000, keep_alive: int = 4, services: Sequence[str] = SERVICES,
                 gossip: bool = True, overrides: dict | None = None) -> dict:
    """One identity's Zenoh config: TLS only, mutual authentication, the team's ACL.

    ``identity`` gives the paths (``ca``, ``cert``, ``key``) as they will be on the machine
    that runs it. Keys as in zenoh 1.x's DEFAULT_CONFIG.json5: ``transport/link/protocols``,
    ``transport/link/tls/{root_ca_certificate, listen_private_key, listen_certificate,
    enable_mtls, connect_private_key, connect_certificate, verify_name_on_connect,
    close_link_on_expiration}``, ``transport/link/tx/{lease, keep_alive}``, ``access_control``.
    ``overrides`` is merged in last, section by section (e.g. ``{"connect": {"retry": {...}}}``).
    """
    if mode not in ("peer", "client", "router"):
        raise CertError(f"zenoh mode {mode!r} is not peer, client or router")
    if mode == "client" and not connect:
        raise CertError("a client needs somewhere to connect (e.g. --connect tls/<router>:7447)")
    if lease_ms <= 0:
        raise CertError(f"--lease-ms must be above 0, got {lease_ms}")
    if keep_alive < 1:
        raise CertError(f"keep_alive must be at least 1, got {keep_alive}")
    files = identity if isinstance(identity, dict) else {"ca": identity.ca, "cert": identity.cert, "key": identity.key}
    ca, cert, key = (str(files[k]) for k in ("ca", "cert", "key"))
    config = {
        "mode": mode,
        "listen": {"endpoints": _check_endpoints(listen, "listen")},
        "connect": {"endpoints": _check_endpoints(connect, "connect")},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": gossip}},
        "transport": {"link": {
            "protocols": ["tls"],
            "tx": {"lease": int(lease_ms), "keep_alive": int(keep_alive)},
            "tls": {"root_ca_certificate": ca, "listen_private_key": key, "listen_certificate": cert,
                    "enable_mtls": True, "connect_private_key": key, "connect_certificate": cert,
                    "verify_name_on_connect": False, "close_link_on_expiration": True},
        }},
        "access_control": team_acl(team, robots, services),
    }
    return _merged(config, overrides or {})


def _merged(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def config_text(config: dict, title: str) -> str:
    """A config as JSON5 text with a header comment."""
    head = "\n".join(f"// {line}" if line else "//" for line in title.splitlines())
    return head + "\n" + json.dumps(config, indent=2) + "\n"


def write_zenoh_config(path: Path, config: dict, title: str) -> Path:
    """Write ``config`` as a commented JSON5 file headed by ``title``; returns the path."""
    path = Path(path)
    path.write_text(config_text(config, title))
    return path


# -- the whole team ------------------------------------------------------------------------------
def make_team_certs(team: str, robots: str | Sequence[str], out_dir: str | Path, *, force: bool = False,
                    days: int = DEFAULT_DAYS, services: Sequence[str] = SERVICES, mode: str = "peer",
                    listen: Sequence[str] | None = None, connect: Sequence[str] = (),
                    router_listen: Sequence[str] = (f"tls/0.0.0.0:{DEFAULT_PORT}",), lease_ms: int = 1000,
                    deploy_dir: str | Path | None = None) -> TeamCerts:
    """Make the team CA, a certificate per robot and service, and each one's Zenoh config.

    ``listen``/``connect``/``mode`` go into the robots' configs (and the world's and the
    monitor's: the monitor always connects as a client). ``deploy_dir``: where each
    identity's directory will be copied on its machine (the configs name files there);
    by default the absolute path of ``out_dir/<id>``. Raises :class:`CertError`.
    """
    _check_team(team)
    robots = parse_robots(robots)
    unknown = [s for s in services if s not in SERVICES]
    if unknown:
        raise CertError(f"unknown services {unknown}; known: {', '.join(SERVICES)}")
    if not isinstance(days, int) or days < 1:
        raise CertError("days must be a whole number of at least 1")
    if deploy_dir is not None and not Path(deploy_dir).is_absolute():
        # A service starts in /, and zenoh reads a relative path from where it was started.
        raise CertError(f"--deploy-dir {deploy_dir!r} must be an absolute path, e.g. /etc/collective/tls")
    if listen is None:
        listen = [f"tls/0.0.0.0:{DEFAULT_PORT}"] if mode == "peer" else []
    # Build every config once before writing anything: bad endpoints fail early.
    dummy = {"ca": Path("ca.pem"), "cert": Path("cert.pem"), "key": Path("key.pem")}
    zenoh_config(dummy, team, robots, mode=mode, listen=listen, connect=connect, lease_ms=lease_ms, services=services)
    if "router" in services:
        zenoh_config(dummy, team, robots, mode="router", listen=router_listen, services=services)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise CertError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise CertError(f"{out}: not empty (it may hold a team's CA key); use --force to overwrite")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise CertError(f"{out}: cannot create: {err}") from None
    out = out.resolve()
    ca_key, ca_cert = _make_ca(team, days)
    ca_pem = _pem_cert(ca_cert)
    try:
        _write(out / "ca.pem", ca_pem)
        _write(out / "ca.key", _pem_key(ca_key), private=True)
        identities: dict[str, IdentityFiles] = {}
        for name in [*robots, *services]:
            d = out / name
            d.mkdir(exist_ok=True)
            key, cert = _make_leaf(name, team, ca_key, ca_cert, days)
            _write(d / "ca.pem", ca_pem)
            _write(d / "cert.pem", _pem_cert(cert))
            _write(d / "key.pem", _pem_key(key), private=True)
            there = Path(deploy_dir) if deploy_dir is not None else d
            files = {"ca": there / "ca.pem", "cert": there / "cert.pem", "key": there / "key.pem"}
            if name == "router":
                config = zenoh_config(files, team, robots, mode="router", listen=router_listen,
                                      lease_ms=lease_ms, services=services)
            elif name == "monitor":
                # watch/record join as a client of whatever the robots connect to or listen on.
                targets = list(connect) or [e.replace("0.0.0.0", "127.0.0.1") for e in listen]
                config = zenoh_config(files, team, robots, mode="client", connect=targets or listen,
                                      lease_ms=lease_ms, services=services) if targets else \
                    zenoh_config(files, team, robots, mode="peer", lease_ms=lease_ms, services=services)
            else:
                config = zenoh_config(files, team, robots, mode=mode, listen=listen, connect=connect,
                                      lease_ms=lease_ms, services=services)
            role = "robot" if name in robots else name
            write_zenoh_config(d / "zenoh.json5", config,
                               f"Zenoh config of {name!r} ({role}) in team {team!r}, made by `collective certs`.\n"
                               "TLS only, mutual authentication against the team CA, the team's access control.\n"
                               "Edit listen/connect endpoints for your network; keep the rest.")
            identities[name] = IdentityFiles(name, d, d / "ca.pem", d / "cert.pem", d / "key.pem",
                                             d / "zenoh.json5")
    except OSError as err:
        raise CertError(f"{out}: cannot write: {err}") from None
    return TeamCerts(team, tuple(robots), out, out / "ca.pem", out / "ca.key", identities)


# -- the command ---------------------------------------------------------------------------------
def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``collective certs`` to the ``collective`` parser."""
    p = subparsers.add_parser(
        "certs", help="make a team CA, robot certificates and TLS + access-control zenoh configs",
        description="Make a team CA, one certificate per robot (CN = robot id) and per team service "
                    f"({', '.join(SERVICES)}), and each one's zenoh JSON5 config: TLS only, mutual "
                    "authentication, each robot may write only its own keys. Point a robot's TOML at "
                    "DIR/<robot>/zenoh.json5 with [zenoh] config_file.")
    p.add_argument("--team", required=True, help="the team's name (the T of collective/T/...)")
    p.add_argument("--robots", required=True, help="comma-separated robot ids, e.g. r1,r2,r3")
    p.add_argument("--out", required=True, metavar="DIR", help="where to write (must be empty unless --force)")
    p.add_argument("--force", action="store_true", help="write into a non-empty DIR, overwriting its files")
    p.add_argument("--days", type=int, default=DEFAULT_DAYS, help=f"validity (default {DEFAULT_DAYS})")
    p.add_argument("--mode", choices=["peer", "client"], default="peer",
                   help="the robots' zenoh mode (client: behind a router; default peer)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help=f"where robots listen (repeatable; default tls/0.0.0.0:{DEFAULT_PORT} for peers)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="where robots connect: teammates, a router (repeatable)")
    p.add_argument("--router-listen", action="append", metavar="ENDPOINT",
                   help=f"where the router listens (default tls/0.0.0.0:{DEFAULT_PORT})")
    p.add_argument("--lease-ms", type=int, default=1000,
                   help="zenoh link lease: a hung peer is noticed after this long (default 1000; 3000 on a PAN)")
    p.add_argument("--deploy-dir", metavar="DIR",
                   help="where each identity's directory will be copied on its machine, e.g. "
                        "/etc/collective/tls (the configs name files there; default: DIR/<id>)")
    p.set_defaults(func=_certs)


def _certs(args: argparse.Namespace) -> int:
    try:
        made = make_team_certs(args.team, args.robots, args.out, force=args.force, days=args.days, mode=args.mode,
                               listen=args.listen, connect=args.connect,
                               router_listen=args.router_listen or (f"tls/0.0.0.0:{DEFAULT_PORT}",),
                               lease_ms=args.lease_ms, deploy_dir=args.deploy_dir)
    except CertError as err:
        print(f"collective: error: {err}", file=sys.stderr)
        return 2
    print(f"team {made.team} CA: {made.ca_cert} (its key {made.ca_key}: keep it off the robots)")
    for name, files in made.identities.items():
        print(f"{name}: {files.cert}, {files.key}, {files.config}")
    print("point each robot's TOML at its config:  [zenoh] config_file = \"<dir>/zenoh.json5\"")
    return 0
