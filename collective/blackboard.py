"""The blackboard: entries, the thesis's routines (put, take, read), versions and merge.

Every entry is owned by one robot and only its owner writes it: the thesis's "own copy
is the master". A robot's board holds its own entries and copies of everyone else's;
each owner numbers its writes with one increasing sequence, so a version vector
``{owner: highest seq}`` says exactly what a board has seen and a delta is "every entry
newer than that". A stale copy relayed late can never overwrite a newer one.

The board is pure and synchronous; listeners are plain callables, and
:class:`collective.board_events.AsyncChanges` turns them into an asyncio queue.
"""

from __future__ import annotations

import math
import re
import time
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

import msgpack

#: Robot ids and team names: lower-case letters, digits, ``_`` and ``-``.
ID_PATTERN = re.compile(r"[a-z0-9_-]{1,32}")
#: Entry paths: up to eight ``/``-separated segments of the same alphabet plus ``.``
#: (not leading, so no ``..``); no Zenoh wildcard or special characters can appear.
PATH_PATTERN = re.compile(r"[a-z0-9_-][a-z0-9_.-]{0,63}(/[a-z0-9_-][a-z0-9_.-]{0,63}){0,7}")

VersionVector = dict[str, int]
Listener = Callable[["Entry"], None]
#: Says why a received entry's value is unacceptable, or ``None`` if it is fine.
Validator = Callable[["Entry"], "str | None"]
#: Why a value may not be stored under a path, or ``None`` (a board path's own check).
ValueCheck = Callable[[Any], "str | None"]


class EntryError(ValueError):
    """An entry (usually received from another robot) is malformed or not acceptable."""


@dataclass(slots=True)
class Entry:
    """One piece of knowledge: a value under a path, as written by its owner.

    Treat it as immutable: boards share entries and never change one in place (it is
    not ``frozen`` only because a frozen dataclass costs four times as much to make, and
    a robot makes a dozen a cycle).

    ``seq`` is the owner's write counter, ``time`` the owner's clock when written and
    ``writer`` the behavior that wrote it. A deleted entry is kept as a tombstone
    (``deleted=True``, value ``None``) so the deletion travels like any other write.
    """

    path: str
    value: Any
    owner: str
    seq: int
    time: float
    writer: str = ""
    deleted: bool = False

    def to_wire(self) -> dict[str, Any]:
        """The wire form (README, "Blackboard"): ``{"v", "o", "s", "t"}`` plus writer and deletion."""
        wire: dict[str, Any] = {"v": self.value, "o": self.owner, "s": self.seq, "t": self.time}
        if self.writer:
            wire["w"] = self.writer
        if self.deleted:
            wire["d"] = True
        return wire

    @classmethod
    def from_wire(cls, path: str, wire: Any) -> Entry:
        """Validate a received entry; raises :class:`EntryError` saying what is wrong."""
        if not isinstance(wire, dict):
            raise EntryError(f"{path}: entry must be a map, got {type(wire).__name__}")
        missing = {"v", "o", "s", "t"} - wire.keys()
        if missing:
            raise EntryError(f"{path}: entry lacks {sorted(missing)}")
        owner, seq, stamp = wire["o"], wire["s"], wire["t"]
        writer, deleted = wire.get("w", ""), wire.get("d", False)
        if not isinstance(owner, str) or not ID_PATTERN.fullmatch(owner):
            raise EntryError(f"{path}: owner {owner!r} is not a robot id")
        if type(seq) is not int or seq <= 0:
            raise EntryError(f"{path}: sequence {seq!r} is not a positive integer")
        if not isinstance(stamp, (int, float)) or isinstance(stamp, bool) or not math.isfinite(stamp):
            raise EntryError(f"{path}: time {stamp!r} is not a finite number")
        if not isinstance(writer, str) or not isinstance(deleted, bool):
            raise EntryError(f"{path}: writer or deletion flag has the wrong type")
        check_path(path)
        return cls(path, None if deleted else wire["v"], owner, seq, float(stamp), writer, deleted)


def _version_hash(e: Entry) -> int:
    return zlib.crc32(f"{e.path}\x00{e.seq}".encode())


#: The most a value may pack to: a teammate takes an entry of up to 64 KiB on the wire
#: (``collective.transport.codec.MAX_PAYLOAD``), and the entry's other fields take a few
#: bytes of that.
MAX_VALUE_BYTES = 63 * 1024
#: msgpack's integers: signed 64-bit, or unsigned 64-bit above that.
_INT_RANGE = (-2 ** 63, 2 ** 64)


def check_value(path: str, value: Any) -> None:
    """Raise :class:`EntryError` unless msgpack can carry ``value`` to a teammate, in an
    entry a teammate takes: ``None``, bools, 64-bit integers, floats, strings, bytes, and
    lists, tuples and maps of them, packing to at most :data:`MAX_VALUE_BYTES`.

    A value made of anything else could not reach a teammate over the network, so a put
    refuses it on every transport, where it is written. Most values are a number or a
    short string, told apart at once; the rest are packed (in C, faster than a walk
    over a list of numbers in Python).
    """
    kind = type(value)
    if kind is int:
        if _INT_RANGE[0] <= value < _INT_RANGE[1]:
            return
    elif kind in (float, bool, type(None)) or (kind is str and len(value) < MAX_VALUE_BYTES // 4):
        return
    try:
        size = len(msgpack.packb(value, use_bin_type=True))
    except (TypeError, ValueError, OverflowError) as err:
        raise EntryError(f"{path}: a board value must be None, a bool, int, float, str or bytes, or lists and "
                         f"maps of them (it travels as msgpack): {err}") from None
    if size > MAX_VALUE_BYTES:
        raise EntryError(f"{path}: the value packs to {size} bytes; a teammate takes at most {MAX_VALUE_BYTES}")


def check_path(path: str) -> None:
    """Raise :class:`EntryError` unless ``path`` is a valid entry path."""
    if not isinstance(path, str) or not PATH_PATTERN.fullmatch(path):
        raise EntryError(f"path {path!r} is not a valid blackboard path")


@dataclass(slots=True)
class MergeResult:
    """What a merge did with each received entry."""

    accepted: list[Entry] = field(default_factory=list)
    stale: list[Entry] = field(default_factory=list)
    #: Each refused entry and why, the reason starting with the entry's ``owner/path``.
    rejected: list[tuple[Entry, str]] = field(default_factory=list)


@dataclass
class Publication:
    """One owner's entries as they stand after a turn, for many boards in one process.

    A team in one process hands every teammate the same publication; a board holding
    exactly what the owner had published before (``base``) takes the owner's section in
    one step and hears of ``delta`` only (:meth:`Blackboard.adopt`), so what is the same
    for every receiver (the section, the delta, which entries a listener wants) is
    worked out once. Never changed once made; boards copy a section before writing to it.
    """

    owner: str
    #: (seq, digest) of the owner's section at the previous publication.
    base: tuple[int, int]
    #: (seq, digest) now.
    top: tuple[int, int]
    section: dict[str, Entry]
    #: Entries newer than ``base``, in seq order.
    delta: list[Entry]
    _wanted: dict[tuple[str, ...], list[Entry]] = field(default_factory=dict, repr=False)
    _merged: MergeResult | None = field(default=None, repr=False)

    def merged(self) -> MergeResult:
        """What adopting it does on a board at ``base``: every delta entry accepted (one
        result for every such board; do not change it)."""
        if self._merged is None:
            self._merged = MergeResult(accepted=self.delta)
        return self._merged

    def wanted(self, prefixes: tuple[str, ...] | None) -> list[Entry]:
        """The delta's entries whose paths start with one of ``prefixes`` (all for ``None``)."""
        if prefixes is None:
            return self.delta
        found = self._wanted.get(prefixes)
        if found is None:
            found = self._wanted[prefixes] = [e for e in self.delta if e.path.startswith(prefixes)]
        return found

    def since(self, seq: int) -> list[Entry]:
        """The section's entries newer than ``seq``, in seq order (for a board that is not at ``base``)."""
        newer = []
        for e in reversed(self.section.values()):
            if e.seq <= seq:
                break
            newer.append(e)
        return newer[::-1]


class Blackboard:
    """One robot's blackboard: its own entries and its copies of the team's."""

    def __init__(self, owner: str, clock: Callable[[], float] = time.time,
                 validator: Validator | None = None, declared: Callable[[str], str | None] | None = None,
                 value_check: Callable[[str], ValueCheck | None] | None = None) -> None:
        """``validator`` judges teammates' entries before they are stored; ``declared`` says
        why a path may not be written here (``None``: it may), and ``value_check`` gives
        the check of its values (``None``: any), both asked the first time this board
        writes the path: what no teammate would take is refused where it is put, not
        kept here while every teammate drops it."""
        if not ID_PATTERN.fullmatch(owner):
            raise EntryError(f"robot id {owner!r} must match {ID_PATTERN.pattern}")
        self.owner = owner
        self._clock = clock
        self._validator = validator
        self._declared = declared
        self._seq = 0
        # Per owner, entries by path in write order (a rewrite moves to the end), so a
        # delta reads backwards from the newest and stops at the first old one.
        self._entries: dict[str, dict[str, Entry]] = {}
        self._vv: VersionVector = {}
        # Per owner, the XOR of a hash of every (path, seq) held: two boards hold the same
        # entries of an owner exactly when their digests agree (to 1 in 2^32), which the
        # highest seq alone cannot tell when an update in the middle went missing.
        self._digests: dict[str, int] = {}
        self._listeners: list[tuple[Listener, tuple[str, ...] | None, bool]] = []
        self._value_check = value_check
        # Per path written before, the check of its values (None: any value).
        self._checks: dict[str, ValueCheck | None] = {}
        # Owners whose section dict is a publication's, shared with other boards: copied
        # before this board first writes to it (see adopt).
        self._borrowed: set[str] = set()

    # -- the thesis's routines ----------------------------------------------------------
    def put(self, path: str, value: Any, writer: str = "") -> Entry:
        """Place a value under ``path``, replacing what was there (thesis 3.4)."""
        try:
            check = self._checks[path]
        except KeyError:
            check_path(path)
            why = self._declared(path) if self._declared is not None else None
            if why is not None:
                raise EntryError(f"{path}: {why}") from None
            check = self._checks[path] = self._value_check(path) if self._value_check is not None else None
        check_value(path, value)
        if check is not None and (why := check(value)) is not None:
            raise EntryError(f"{path}: {why} (every teammate would refuse it)")
        return self._write(path, value, writer, deleted=False)

    def update(self, path: str, value: Any, writer: str = "") -> Entry | None:
        """Put ``value`` only if it differs from what is there; returns the new entry if any.

        Readings and ratings that stay the same then cost the team nothing to share.
        """
        held = self._entries.get(self.owner, {}).get(path)
        if held is not None and not held.deleted and held.value == value:
            return None
        return self.put(path, value, writer)

    def take(self, path: str, writer: str = "") -> Any:
        """Remove an own entry and return its value (``None`` if absent)."""
        current = self._entries.get(self.owner, {}).get(path)
        if current is None or current.deleted:
            return None
        self._write(path, None, writer, deleted=True)
        return current.value

    def read(self, path: str, owner: str | None = None, default: Any = None) -> Any:
        """The value under ``path`` written by ``owner`` (this robot by default)."""
        entry = self._entries.get(owner or self.owner, {}).get(path)
        if entry is None or entry.deleted:
            return default
        return entry.value

    def forged(self, e: Entry) -> bool:
        """Whether ``e``, heard under our own name, is newer than anything we wrote at its
        path (tombstones included): then we did not write it, and it would shadow us."""
        mine = self._entries.get(self.owner, {}).get(e.path)
        return mine is None or e.seq > mine.seq

    def reassert(self, path: str, above: int) -> Entry:
        """Rewrite our own entry at ``path`` (a tombstone if we have none) with a sequence
        number above ``above``: somebody put an entry under our name, and ours must win."""
        self._seq = max(self._seq, above)
        mine = self._entries.get(self.owner, {}).get(path)
        if mine is None or mine.deleted:
            return self._write(path, None, "reassert", deleted=True)
        return self._write(path, mine.value, mine.writer, deleted=False)

    def entry(self, path: str, owner: str | None = None) -> Entry | None:
        """The live entry itself, with its metadata, or ``None``."""
        entry = self._entries.get(owner or self.owner, {}).get(path)
        return None if entry is None or entry.deleted else entry

    def section(self, prefix: str, owner: str | None = None) -> dict[str, Any]:
        """Every live value whose path starts with ``prefix/`` (or equals it), by path.

        With ``owner=None`` this robot's own section; pass ``"*"`` for all owners, keyed
        by ``(owner, path)``.
        """
        stem = prefix.rstrip("/") + "/"
        owners = self._entries if owner == "*" else [owner or self.owner]
        out: dict[Any, Any] = {}
        for who in owners:
            for path, e in self._entries.get(who, {}).items():
                if e.deleted or not (path == prefix or path.startswith(stem)):
                    continue
                out[(who, path) if owner == "*" else path] = e.value
        return out

    @property
    def seq(self) -> int:
        """The highest sequence number this robot has given one of its own entries."""
        return self._seq

    def restore_own(self, entries: Iterable[Entry]) -> list[Entry]:
        """Adopt this robot's own entries recovered from the team after a restart.

        The sequence counter resumes past the highest recovered number, so no later write
        can be mistaken for an old one. Returns the entries adopted.
        """
        adopted = []
        for e in sorted(entries, key=lambda e: e.seq):
            if e.owner != self.owner:
                continue
            held = self._entries.get(self.owner, {}).get(e.path)
            if held is None or held.seq < e.seq:
                self._store(e)
                adopted.append(e)
            self._seq = max(self._seq, e.seq)
        return adopted

    def owners(self) -> list[str]:
        """Every robot this board has heard from, sorted."""
        return sorted(self._vv)

    # -- versions, snapshot, delta -------------------------------------------------------
    def version_vector(self) -> VersionVector:
        """What this board has seen: each owner's highest sequence (a copy)."""
        return dict(self._vv)

    def digests(self) -> dict[str, int]:
        """Per owner, a digest of exactly which versions of its entries this board holds."""
        return dict(self._digests)

    def snapshot(self) -> list[Entry]:
        """Every entry, tombstones included, in (owner, seq) order."""
        return [e for who in sorted(self._entries) for e in self._entries[who].values()]

    def delta(self, since: Mapping[str, int], owners: Iterable[str] | None = None) -> list[Entry]:
        """Entries newer than the version vector ``since``, optionally only of ``owners``,
        in (owner, seq) order."""
        out: list[Entry] = []
        for who in sorted(self._entries if owners is None else owners):
            floor = since.get(who, 0)
            newer: list[Entry] = []
            for e in reversed(self._entries.get(who, {}).values()):
                if e.seq <= floor:
                    break
                newer.append(e)
            out += reversed(newer)
        return out

    # -- merge -----------------------------------------------------------------------------
    def merge(self, entries: Iterable[Entry]) -> MergeResult:
        """Take in other robots' entries: newer sequence wins, own entries never yield.

        An entry claiming to be this robot's is rejected (our own copy is the master);
        one no newer than what we hold is counted stale and dropped; one the board's
        validator objects to is rejected before it is stored, so a malformed value can
        never shadow the owner's later, good ones.
        """
        result = MergeResult()
        for e in entries:
            if e.owner == self.owner:
                result.rejected.append((e, f"{e.owner}/{e.path}: claims to be this robot's own entry"))
                continue
            held = self._entries.get(e.owner, {}).get(e.path)
            if held is not None and held.seq >= e.seq:
                result.stale.append(e)
                continue
            reason = self._validator(e) if self._validator is not None and not e.deleted else None
            if reason is not None:
                result.rejected.append((e, reason))
                continue
            self._store(e)
            result.accepted.append(e)
        return result

    def publication(self, base: tuple[int, int] = (0, 0)) -> Publication:
        """This robot's own entries now, and those written since ``base`` (the (seq, digest)
        of the previous publication), for :meth:`adopt` on teammates' boards."""
        section = dict(self._entries.get(self.owner, {}))
        top = (self._seq, self._digests.get(self.owner, 0))
        return Publication(self.owner, base, top, section, self.delta({self.owner: base[0]}, owners=[self.owner]))

    def adopt(self, pub: Publication, checked: bool = False) -> MergeResult:
        """Take in a teammate's :class:`Publication`: what :meth:`merge` of its new entries does.

        A board that holds exactly the owner's section as of ``pub.base`` takes the
        published section as its own copy (shared until this board writes to it) and
        tells its listeners of the delta; any other board merges the entries it lacks.
        ``checked`` says the delta has passed a validator like this board's (one task's
        boards in one process), so it is not checked again; otherwise entries are checked
        and, if any is refused, merged one by one so that only the bad ones are left out.
        """
        owner = pub.owner
        if owner == self.owner:
            return self.merge(pub.delta)
        held = (self._vv.get(owner, 0), self._digests.get(owner, 0))
        if held != pub.base:
            return self.merge(pub.since(held[0]))
        if not checked and self.refused(pub.delta):
            return self.merge(pub.delta)
        self._entries[owner] = pub.section
        self._borrowed.add(owner)
        self._vv[owner], self._digests[owner] = pub.top
        for listener, prefixes, own in self._listeners:
            if not own:
                for e in pub.wanted(prefixes):
                    listener(e)
        return pub.merged()

    def refused(self, entries: Iterable[Entry]) -> list[tuple[Entry, str]]:
        """Which of ``entries`` this board's validator refuses, and why (nothing is stored)."""
        if self._validator is None:
            return []
        return [(e, why) for e in entries if not e.deleted and (why := self._validator(e)) is not None]

    # -- change notification -------------------------------------------------------------
    def subscribe(self, listener: Listener, prefixes: tuple[str, ...] | None = None,
                  own: bool = False) -> Callable[[], None]:
        """Call ``listener(entry)`` after every stored change (only of paths starting with
        one of ``prefixes``, when given; only of this robot's own writes, with ``own``);
        returns an unsubscribe function."""
        item = (listener, prefixes, own)
        self._listeners.append(item)
        return lambda: self._listeners.remove(item)

    # -- internals -----------------------------------------------------------------------
    def _write(self, path: str, value: Any, writer: str, deleted: bool) -> Entry:
        self._seq += 1
        e = Entry(path, value, self.owner, self._seq, self._clock(), writer, deleted)
        self._store(e)
        return e

    def _store(self, e: Entry) -> None:
        mine = self._entries.get(e.owner)
        if mine is None:
            mine = self._entries[e.owner] = {}
        elif e.owner in self._borrowed:
            mine = self._entries[e.owner] = dict(mine)
            self._borrowed.discard(e.owner)
        old = mine.pop(e.path, None)
        digest = self._digests.get(e.owner, 0) ^ _version_hash(e)
        self._digests[e.owner] = digest ^ _version_hash(old) if old is not None else digest
        mine[e.path] = e
        if e.seq > self._vv.get(e.owner, 0):
            self._vv[e.owner] = e.seq
        else:
            # Arrived out of order: keep the owner's entries in seq order for delta().
            self._entries[e.owner] = dict(sorted(mine.items(), key=lambda kv: kv[1].seq))
        for listener, prefixes, own in self._listeners:
            if (prefixes is None or e.path.startswith(prefixes)) and (not own or e.owner == self.owner):
                listener(e)
