"""A ``msgpack`` decoder for zenoh-cli, so a person can read the team's traffic.

zenoh-cli (``pip install zenoh-cli``) loads decoders from the entry point group
``zenoh_cli.codecs.decoders`` and calls each as ``f(key: zenoh.KeyExpr, payload: bytes) -> str``
for every sample or reply, printing the string through its ``--line`` template (``{value}`` by
default, so use ``--line '{key} {value}'`` to see the key too). With this module registered
(see pyproject.toml)::

    zenoh --mode client --connect tcp/127.0.0.1:7447 --cfg scouting/multicast/enabled:false \\
        subscribe -k 'collective/**' --decoder msgpack --line '{key} {value}'

prints one line per sample, for instance::

    collective/t/r1/bb/heading o=r1 s=12 t=2025-01-01T12:00:00.250Z v=1.5
    collective/t/r1/bb/map/1/0 o=r1 s=13 t=2025-01-01T12:00:00.250Z v=tile@(16,0) 16x16 unknown=200 empty=50 full=6
    collective/t/r2/ring token team=t epoch=1 seq=41 holder=r2 order=[r1,r2] vv={r1:13,r2:9}

The decoder is for eyes, not for the robots: it accepts anything and never raises (a
monitor must not die, or go quiet, on the rogue input it is most wanted for), keeps every
result on one line, shows bytes as ``<N bytes>`` and tiles as counts of their cells, and
says ``<not msgpack: ...>`` for what does not decode. It depends on msgpack only, not on
the rest of collective, so it keeps working whatever state the robots' code is in.
"""

from __future__ import annotations

import json
import math
import re
from datetime import datetime, timezone
from typing import Any

import msgpack

__all__ = ["decode_msgpack"]

#: Robot ids, teams and other bare words print unquoted in ids and orders (README, "The key space").
_BARE = re.compile(r"[a-z0-9_-]+")
#: Bounds on what one line shows: a monitor line must stay a line, whatever arrives.
MAX_ITEMS = 32
MAX_DEPTH = 6
MAX_LINE = 2000
#: Bytes of a non-msgpack payload shown, as text or hex.
PREVIEW = 24
#: ``t`` values in this range are unix times and print as UTC; others print as numbers.
_UNIX_RANGE = (1e9, 1e10)
#: Fields of an entry and of a ring message, in the order they read best.
#: What msgpack's exceptions mean, in words a person reads at a glance.
_REASONS = {"ExtraData": "trailing bytes after a value", "FormatError": "invalid first byte",
            "StackError": "nested too deep"}
_ENTRY_FIELDS = ("o", "s", "t", "w", "d", "v")
_TOKEN_FIELDS = ("kind", "team", "epoch", "seq", "holder", "sender", "by", "order", "vv")


class _Map(tuple):
    """A decoded msgpack map as its (key, value) pairs.

    msgpack allows any key, arrays and maps included, which Python dicts cannot hold; keeping
    pairs lets the decoder show every map instead of failing on an unhashable key.
    """


def decode_msgpack(key: Any, payload: Any) -> str:
    """One readable line for ``payload`` received on ``key``; never raises.

    ``key`` is a ``zenoh.KeyExpr`` (what zenoh-cli passes) or a string; ``payload`` is
    ``bytes`` (what zenoh-cli passes), ``bytearray``, ``memoryview`` or ``zenoh.ZBytes``.
    """
    try:
        data = _as_bytes(payload)
    except Exception:
        return f"<not bytes: {type(payload).__name__}>"
    try:
        line = _decode(str(key), data)
    except Exception as err:  # a last resort: the monitor must keep printing
        line = f"<undecodable: {type(err).__name__}>"
    if len(line) > MAX_LINE:
        line = f"{line[:MAX_LINE]}...(+{len(line) - MAX_LINE} chars)"
    return line


def _as_bytes(payload: Any) -> bytes:
    if isinstance(payload, bytes):
        return payload
    if isinstance(payload, (bytearray, memoryview)):
        return bytes(payload)
    # zenoh.ZBytes, without importing zenoh (ints have a to_bytes too, meaning something else).
    to_bytes = None if isinstance(payload, int) else getattr(payload, "to_bytes", None)
    if callable(to_bytes):
        return bytes(to_bytes())
    raise TypeError(f"payload of type {type(payload).__name__}")


def _decode(key: str, data: bytes) -> str:
    if not data:
        # zenoh-cli passes a delete sample's (empty) payload through the decoder too.
        return "<empty payload>"
    try:
        value = msgpack.unpackb(data, raw=False, strict_map_key=False, use_list=False,
                                object_pairs_hook=_Map, unicode_errors="replace")
    except Exception as err:  # msgpack raises several unrelated exception types
        return _not_msgpack(data, err)
    parts = key.split("/")
    kind = parts[3] if len(parts) >= 4 and parts[0] == "collective" else ""
    if kind == "bb" and len(parts) > 4:
        return _entry(value)
    if kind == "ring":
        return _ring(value)
    if kind == "log" and isinstance(value, str):
        return _render(value)[1:-1]  # the text itself, escapes kept so it stays one line
    return _render(value)


def _not_msgpack(data: bytes, err: Exception) -> str:
    head = data[:PREVIEW]
    more = "..." if len(data) > PREVIEW else ""
    try:
        text = head.decode("ascii")
        preview = json.dumps(text + more) if text.isprintable() else None
    except UnicodeDecodeError:
        preview = None
    if preview is None:
        preview = f"0x{head.hex()}{more}"
    reason = _REASONS.get(type(err).__name__)
    if reason is None:
        # "incomplete input", or a length ("exceeds max_map_len") beyond the bytes there are.
        message = str(err)
        truncated = "incomplete input" in message or "exceeds max_" in message
        reason = "truncated" if truncated else (message[:60].replace("\n", " ") or type(err).__name__)
    return f"<not msgpack: {len(data)} bytes {preview} ({reason})>"


def _as_dict(value: Any) -> dict[str, Any] | None:
    """``value`` as a dict when it is a map with string keys (every shape we know is)."""
    if isinstance(value, _Map) and all(isinstance(k, str) for k, _ in value):
        return dict(value)
    return None


def _entry(value: Any) -> str:
    """``o=r1 s=12 t=... v=...``: a blackboard entry, or what claims to be one."""
    wire = _as_dict(value)
    if wire is None or not {"v", "o", "s"} <= wire.keys():
        # Say so: something on a bb key that is not an entry is exactly what a person hunts.
        return f"(not an entry) {_render(value)}"
    fields = []
    for name in _ENTRY_FIELDS:
        if name not in wire:
            continue
        field = wire[name]
        if name == "d":
            fields.append("deleted" if field is True else f"d={_render(field)}")
        elif name == "t":
            fields.append(f"t={_time(field)}")
        elif name == "v":
            fields.append(f"v={_value(field)}")
        else:
            fields.append(f"{name}={_bare(field)}")
    fields += [f"{_bare(name)}={_render(field)}" for name, field in wire.items() if name not in _ENTRY_FIELDS]
    return " ".join(fields)


def _ring(value: Any) -> str:
    """``token team=t epoch=1 seq=4 holder=r2 order=[r1,r2] vv={r1:3}`` or ``taken ... by=r2``."""
    wire = _as_dict(value)
    if wire is None or wire.get("kind") not in ("token", "taken"):
        return f"(not a ring message) {_render(value)}"
    fields = [wire["kind"]]
    fields += [f"{name}={_bare(wire[name])}" for name in _TOKEN_FIELDS[1:] if name in wire]
    fields += [f"{_bare(name)}={_render(field)}" for name, field in wire.items() if name not in _TOKEN_FIELDS]
    return " ".join(fields)


def _value(value: Any) -> str:
    """An entry's value: a tile summarised, anything else rendered."""
    tile = _as_dict(value)
    if tile is not None and "cells" in tile:
        return _tile(tile)
    return _render(value)


def _tile(tile: dict[str, Any]) -> str:
    """``tile@(x,y) WxH unknown=N empty=N full=N``: the counts a person checks, not the bytes."""
    cells = tile["cells"]
    origin = f"tile@({_render(tile.get('x'))},{_render(tile.get('y'))})"
    w, h = tile.get("w"), tile.get("h")
    shape = f"{_render(w)}x{_render(h)}"
    if not isinstance(cells, bytes):
        return f"{origin} {shape} cells={_render(cells)} (not bytes)"
    # int8 -1, 0, 1 as raw bytes; anything else is counted, since it means a bad tile.
    unknown, empty, full = cells.count(b"\xff"), cells.count(b"\x00"), cells.count(b"\x01")
    line = f"{origin} {shape} unknown={unknown} empty={empty} full={full}"
    if (other := len(cells) - unknown - empty - full):
        line += f" other={other}"
    if not (type(w) is int and type(h) is int and w * h == len(cells)):
        line += f" (cells are {len(cells)} bytes)"
    extra = {k: v for k, v in tile.items() if k not in ("x", "y", "w", "h", "cells")}
    if extra:
        line += " " + " ".join(f"{_bare(k)}={_render(v)}" for k, v in extra.items())
    return line


def _time(stamp: Any) -> str:
    """A unix time as UTC with milliseconds; anything else as it is."""
    if (isinstance(stamp, (int, float)) and not isinstance(stamp, bool) and math.isfinite(stamp)
            and _UNIX_RANGE[0] <= stamp < _UNIX_RANGE[1]):
        when = datetime.fromtimestamp(stamp, timezone.utc)
        return when.isoformat(timespec="milliseconds").replace("+00:00", "Z")
    return _render(stamp)


def _bare(value: Any) -> str:
    """Ids unquoted: ``r1``, ``[r1,r2]``, ``{r1:3}``; anything else rendered as usual."""
    if isinstance(value, str) and _BARE.fullmatch(value):
        return value
    if isinstance(value, tuple) and not isinstance(value, _Map) and len(value) <= MAX_ITEMS \
            and all(isinstance(v, str) and _BARE.fullmatch(v) for v in value):
        return "[" + ",".join(value) + "]"
    pairs = _as_dict(value)
    if pairs is not None and len(pairs) <= MAX_ITEMS and all(
            _BARE.fullmatch(k) and type(v) is int for k, v in pairs.items()):
        return "{" + ",".join(f"{k}:{v}" for k, v in pairs.items()) + "}"
    return _render(value)


def _render(value: Any, depth: int = 0) -> str:
    """Compact JSON-like text of a decoded msgpack value, bounded in depth and width."""
    if value is None:
        return "null"
    if value is True or value is False:
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # nan, inf and -inf print as themselves: worth seeing
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # quoted, newlines escaped
    if isinstance(value, bytes):
        return f"<{len(value)} bytes>"
    if isinstance(value, msgpack.Timestamp):
        return _time(value.to_unix())
    if isinstance(value, msgpack.ExtType):
        return f"<ext {value.code}: {len(value.data)} bytes>"
    if isinstance(value, tuple):  # arrays (use_list=False) and maps (_Map)
        if depth >= MAX_DEPTH:
            return "{...}" if isinstance(value, _Map) else "[...]"
        shown = value[:MAX_ITEMS]
        if isinstance(value, _Map):
            items = [f"{_render(k, depth + 1)}:{_render(v, depth + 1)}" for k, v in shown]
        else:
            items = [_render(v, depth + 1) for v in shown]
        if len(value) > MAX_ITEMS:
            items.append(f"...+{len(value) - MAX_ITEMS}")
        body = ",".join(items)
        return "{" + body + "}" if isinstance(value, _Map) else "[" + body + "]"
    return f"<{type(value).__name__}>"
