"""msgpack on the wire, with ``application/msgpack`` as the Zenoh encoding.

Decoding never trusts its input: anything that is not msgpack, or not the shape a
receiver needs, raises :class:`CodecError` with a reason the receiver can report.
"""

from __future__ import annotations

from typing import Any

import msgpack
import zenoh

from collective.blackboard import Entry, EntryError

ENCODING = zenoh.Encoding("application/msgpack")
#: Largest payload a robot accepts: a map tile is 256 bytes; nothing honest is near this.
MAX_PAYLOAD = 64 * 1024


class CodecError(ValueError):
    """A payload could not be decoded or has the wrong shape."""


def encode(value: Any) -> bytes:
    """``value`` as msgpack, bytes as bytes (the key space's encoding)."""
    return msgpack.packb(value, use_bin_type=True)


def decode(payload: bytes) -> Any:
    """A payload from the key space; raises :class:`CodecError` for one too big or not msgpack."""
    if len(payload) > MAX_PAYLOAD:
        raise CodecError(f"payload of {len(payload)} bytes is over the {MAX_PAYLOAD}-byte limit")
    try:
        return msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as err:  # msgpack raises several unrelated exception types
        raise CodecError(f"not msgpack ({type(err).__name__})") from None


def encode_entry(entry: Entry) -> bytes:
    """An entry's wire form (README, "Blackboard"), encoded."""
    return encode(entry.to_wire())


def decode_entry(robot: str, path: str, payload: bytes) -> Entry:
    """An entry received on ``collective/T/<robot>/bb/<path>``, checked against its key."""
    try:
        entry = Entry.from_wire(path, decode(payload))
    except EntryError as err:
        raise CodecError(str(err)) from None
    if entry.owner != robot:
        raise CodecError(f"{path}: entry claims owner {entry.owner!r} on {robot!r}'s key")
    return entry
