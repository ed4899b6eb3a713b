"""Zenoh session settings from a robot's config, or a deploy/ JSON5 file untouched."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # zenoh loads in to_config: reading settings (and `--help`) stays light
    import zenoh

MODES = ("peer", "client", "router")
#: A zenoh endpoint: ``<protocol>/<address>[?<metadata>][#<config>]``.
ENDPOINT = re.compile(r"[a-z][a-z0-9+-]*/[^\s/?#][^\s]*")
#: A killed robot vanishes within milliseconds; a hung one only when its lease runs out.
DEFAULT_LEASE_MS = 1000


class ConfigError(ValueError):
    """A Zenoh setting or config file is not usable."""


#: Protocols whose address is a host and a port: zenoh would retry a bad one for ever, silently.
_PORTED = ("tcp", "udp", "tls", "quic", "ws")


def endpoint_port(endpoint: str) -> int | None:
    """The port of an endpoint whose protocol has one (``tcp/127.0.0.1:7447``: 7447);
    ``None`` for another protocol; -1 when it should have one and has none a port is
    written as (no host, or not ASCII digits)."""
    protocol, _, address = endpoint.partition("/")
    if protocol not in _PORTED:
        return None
    host, colon, port = re.split(r"[?#]", address, maxsplit=1)[0].rpartition(":")
    return int(port) if colon and host and port.isascii() and port.isdigit() else -1


def check_endpoint(endpoint: object, kind: str) -> str:
    """``endpoint`` if it is ``<protocol>/<address>`` with, for a protocol that has one, a
    port (1 to 65535 to connect to, 0 to 65535 to listen on: 0 picks a free one); else
    :class:`ConfigError` (``kind``: listen or connect)."""
    if not isinstance(endpoint, str) or not ENDPOINT.fullmatch(endpoint):
        raise ConfigError(f"{kind} endpoint {endpoint!r} is not <protocol>/<address>, e.g. tcp/127.0.0.1:7447")
    least = 1 if kind == "connect" else 0
    port = endpoint_port(endpoint)
    if port is not None and not least <= port <= 65535:
        raise ConfigError(f"{kind} endpoint {endpoint!r} needs a port, <protocol>/<host>:<port> with a port "
                          f"{least} to 65535, e.g. tcp/127.0.0.1:7447")
    return endpoint


@dataclass
class ZenohSettings:
    """How a process joins the team's Zenoh network."""

    mode: str = "peer"
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    multicast_scouting: bool = False
    lease_ms: int = DEFAULT_LEASE_MS
    #: A zenoh JSON5 config (deploy/zenoh/*.json5); when set it is used as it is and
    #: the fields above are ignored, so operators keep full control of TLS, ACLs, etc.
    config_file: str | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"zenoh mode {self.mode!r} is not one of {', '.join(MODES)}")
        if type(self.lease_ms) is not int or self.lease_ms <= 0:
            raise ConfigError(f"zenoh lease_ms must be a positive whole number of milliseconds, got {self.lease_ms!r}")
        if not isinstance(self.multicast_scouting, bool):
            raise ConfigError(f"zenoh multicast_scouting must be true or false, got {self.multicast_scouting!r}")
        if self.config_file is not None and not isinstance(self.config_file, str):
            raise ConfigError(f"zenoh config_file must be a path, got {self.config_file!r}")
        for kind, endpoints in (("listen", self.listen), ("connect", self.connect)):
            if not isinstance(endpoints, list):
                raise ConfigError(f"zenoh {kind} must be a list of endpoints, got {endpoints!r}")
            for e in endpoints:
                check_endpoint(e, kind)

    @classmethod
    def from_dict(cls, table: dict) -> ZenohSettings:
        """From a robot TOML's ``[zenoh]`` table."""
        known = {"mode", "listen", "connect", "multicast_scouting", "lease_ms", "config_file"}
        unknown = set(table) - known
        if unknown:
            raise ConfigError(f"unknown [zenoh] settings: {', '.join(sorted(unknown))}")
        return cls(**table)

    def lease(self) -> float:
        """The session's lease in seconds: a config file's own (``transport/link/tx/lease``;
        deploy/zenoh/pan-peer.json5 sets 3 s), else ``lease_ms``."""
        if self.config_file:
            return json.loads(self.to_config().get_json("transport/link/tx/lease")) / 1000
        return self.lease_ms / 1000

    def to_config(self) -> zenoh.Config:
        """The zenoh.Config these settings describe."""
        import zenoh

        if self.config_file:
            path = Path(self.config_file)
            if not path.is_file():
                raise ConfigError(f"{path}: {'a folder, not a' if path.is_dir() else 'no such'} zenoh config file")
            try:
                return zenoh.Config.from_file(str(path))
            except Exception as err:  # zenoh raises its own ZError for a bad file
                raise ConfigError(f"{path}{_zenoh_said(str(err))}") from None
        config = zenoh.Config()
        config.insert_json5("mode", json.dumps(self.mode))
        config.insert_json5("listen/endpoints", json.dumps(self.listen))
        config.insert_json5("connect/endpoints", json.dumps(self.connect))
        config.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        if self.mode == "router" and not self.multicast_scouting:
            # A router waits this long on opening for what scouting finds (500 ms by
            # default); with multicast off nothing comes, and `collective sim` would start
            # its robots half a second late.
            config.insert_json5("scouting/delay", "0")
        config.insert_json5("transport/link/tx/lease", json.dumps(self.lease_ms))
        return config

    def endpoints(self) -> list[str]:
        """Where a session of these settings listens: a config file's own endpoints, else
        the listen list."""
        if not self.config_file:
            return list(self.listen)
        config = self.to_config()
        endpoints = json.loads(config.get_json("listen/endpoints"))
        if isinstance(endpoints, dict):  # zenoh's per-mode form: {"router": [...], "peer": [...]}
            endpoints = endpoints.get(json.loads(config.get_json("mode")), [])
        return list(endpoints)

    def where(self) -> str:
        """:meth:`endpoints`, for a process to say (a config file named)."""
        if not self.config_file:
            return ", ".join(self.listen) or "no endpoint (it connects out)"
        return f"{', '.join(self.endpoints()) or 'no endpoint of its own'} (from {self.config_file})"


def zenoh_message(text: str) -> str:
    """The part of a zenoh error a person can act on: zenoh wraps it in Rust debug output
    (``Json5Err(Message { msg: "..." ...})``) and appends source paths (``at /root/...``)."""
    if 'msg: "' in text:
        text = text.split('msg: "', 1)[1].split('"', 1)[0]
    return text.split(" at /")[0].split(": [")[0].strip().rstrip(":.") or "no reason given"


def _zenoh_said(text: str) -> str:
    """Zenoh's complaint about a config file, on one line: ``:line:col: what`` from its
    parser's multi-line picture, without the Rust source location it ends with."""
    place = re.search(r"-->\s*(\d+):(\d+)", text) or re.search(r"Location \{ line: (\d+), column: (\d+) \}", text)
    said = [line.strip()[2:] for line in text.splitlines() if line.strip().startswith("= ")]
    what = re.sub(r"\s+at \S+\.rs:\d+\.?$", "", said[0] if said else text.strip().splitlines()[0])
    if 'msg: "' in what:  # a serde error in Rust's debug form: its message only
        what = zenoh_message(what)
    return f":{place[1]}:{place[2]}: {what}" if place else f": {what}"
