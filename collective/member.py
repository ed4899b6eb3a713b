"""A robot's membership of its team, without I/O: intake, the ring, publishing, answers.

Like :mod:`collective.ring`, this is a protocol object in the manner of h11: samples
heard on the key space and the clock go in; puts, fetches and log lines come out as
values for a driver (:mod:`collective.robot`) to carry out over Zenoh. Nothing here
opens a socket or starts a thread, so every rule is tested on its own.

:class:`Intake` is the one place a sample of a team's key space is parsed, decoded and
checked (key, codec, author against key, membership); the robot, the observer and the
world process all use it and count what it rejects.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence, TypeVar, Union

from collective.blackboard import Entry
from collective.ring import Announce, Effect, Fetch, Log, Message, PublishOwn, Ring, RingError, SendToken, Token, \
    message_from_wire
from collective.task import UNDECLARED
from collective.taskboard import REJECTIONS_KEPT
from collective.transport.codec import CodecError, decode, decode_entry, encode, encode_entry
from collective.transport.keys import KeySpaceError, TeamKeys, intersects, kind_of


# -- what intake hears -------------------------------------------------------------------------
@dataclass(frozen=True)
class HeardEntry:
    entry: Entry


@dataclass(frozen=True)
class HeardRing:
    message: Message


@dataclass(frozen=True)
class HeardAlive:
    robot: str
    alive: bool


@dataclass(frozen=True)
class HeardOther:
    """A well-formed sample nobody acts on (a log line, a body request)."""

    robot: str
    kind: str


Heard = Union[HeardEntry, HeardRing, HeardAlive, HeardOther]


@dataclass
class Intake:
    """Parses and checks samples of one team's key space; counts and keeps what it rejects."""

    keys: TeamKeys
    #: The team's members; ``None`` takes any robot id (a bystander that does not know the team).
    members: Sequence[str] | None = None
    rejected: int = 0
    #: The latest rejection reasons (bounded: a rogue peer must not grow our memory).
    reasons: deque[str] = field(default_factory=lambda: deque(maxlen=REJECTIONS_KEPT))
    #: Reasons not yet reported by the owner (see :meth:`Member.heard`), bounded alike.
    fresh: deque[str] = field(default_factory=lambda: deque(maxlen=REJECTIONS_KEPT))

    def reject(self, reason: str) -> None:
        self.rejected += 1
        self.reasons.append(reason)
        self.fresh.append(reason)

    def take(self, key: str, payload: bytes, kind: str = "put") -> Heard | None:
        """One sample (``kind``: ``put``, ``delete``, ``alive`` or ``gone``); ``None`` if rejected."""
        try:
            robot, what, rest = self.keys.parse(key)
        except KeySpaceError as err:
            self.reject(str(err))
            return None
        if self.members is not None and robot not in self.members:
            self.reject(f"{key}: {robot!r} is not a member of team {self.keys.team!r} {list(self.members)} (do all "
                        f"the robots' TOMLs list the same members?)")
            return None
        if what == "alive":
            return HeardAlive(robot, kind != "gone")
        if kind == "delete":
            if what == "bb":
                self.reject(f"a delete on {key}: entries are removed by tombstones")
                return None
            return HeardOther(robot, what)
        try:
            if what == "bb":
                return HeardEntry(decode_entry(robot, rest, payload))
            if what == "ring":
                message = message_from_wire(decode(payload))
                author = message.sender if isinstance(message, Token) else message.by
                if author != robot:
                    raise RingError(f"a ring message from {author!r} on {robot!r}'s key")
                return HeardRing(message)
        except (CodecError, RingError) as err:
            self.reject(f"{key}: {err}")
            return None
        return HeardOther(robot, what)

    def entries(self, replies: Iterable[tuple[str, bytes]], why: str) -> list[Entry]:
        """The entries among query replies (``why`` names the query in rejections)."""
        out = []
        for key, payload in replies:
            heard = self.take(key, payload)
            if isinstance(heard, HeardEntry):
                out.append(heard.entry)
            elif heard is not None:
                self.reject(f"{why}: {key} is not a board entry")
        return out


S = TypeVar("S")


def ring_first(samples: Iterable[S], key: Callable[[S], str]) -> tuple[list[S], list[S]]:
    """A drained batch split into ring samples, then the rest (liveliness and board entries) in order.

    A driver hands the first part to :meth:`Member.heard_ring` without the board lock and
    carries the outputs out at once: a token's new holder says it took it however long
    the control cycle keeps the board. The rest, the entries that came with the token
    among them, then complete the turn.
    """
    ring, rest = [], []
    for s in samples:
        (ring if kind_of(key(s)) == "ring" else rest).append(s)
    return ring, rest


# -- what a member asks its driver to do ----------------------------------------------------------
@dataclass(frozen=True)
class Put:
    """Put ``payload`` on ``key``."""

    key: str
    payload: bytes


@dataclass(frozen=True)
class Ask:
    """Query ``selector`` (each robot's copy) and hand the replies to :meth:`Member.fetched`."""

    selector: str


@dataclass(frozen=True)
class Say:
    """Tell a person: on this robot's log key and in the process log (a warning, unless
    ``routine``)."""

    message: str
    kind: str
    routine: bool = False


Output = Union[Put, Ask, Say]


@dataclass
class MemberStats:
    """What a member sent, for its log and the benchmarks."""

    published_bytes: int = 0
    ring_bytes: int = 0
    hops: int = 0
    forged: int = 0


#: Rejections said on the log key per second, at most: a flood of garbage must not make a
#: robot flood its log key in turn. The rest are counted and said as a number.
SAY_PER_SECOND = 20


class Member:
    """One robot's side of the team protocol over its (task's) board.

    The caller serialises calls (the driver holds the board lock around them) and
    carries out the outputs in order.
    """

    def __init__(self, keys: TeamKeys, robot: str, board: Any, ring: Ring) -> None:
        self.keys, self.robot, self.board, self.ring = keys, robot, board, ring
        self.intake = Intake(keys, ring.order)
        self.stats = MemberStats()
        self._said_in: tuple[int, int] = (0, 0)  # (second, rejections said in it)
        self._unsaid = 0
        self._hinted = False  # said once why a whole team's entries may all be refused

    @property
    def holding(self) -> bool:
        """Whether this robot holds the token (then a cycle's changes are worth a wake-up)."""
        return self.ring.holding is not None

    def due(self, now: float, within: int = 1) -> bool:
        """Whether this robot holds the token or is at most ``within`` hops from taking it
        (see :meth:`Ring.due`)."""
        return self.ring.due(now, within)

    @property
    def bb(self):  # noqa: ANN201 (a Blackboard; typed loosely to keep tasks' boards duck-typed)
        return self.board.blackboard

    def _ring(self, effects: list[Effect]) -> list[Output]:
        out: list[Output] = []
        for e in effects:
            if isinstance(e, PublishOwn):
                for entry in self.bb.delta({self.robot: e.since}, owners=[self.robot]):
                    payload = encode_entry(entry)
                    self.stats.published_bytes += len(payload)
                    out.append(Put(self.keys.entry(self.robot, entry.path), payload))
            elif isinstance(e, (SendToken, Announce)):
                payload = encode((e.token if isinstance(e, SendToken) else e.taken).to_wire())
                if isinstance(e, SendToken):
                    self.stats.ring_bytes += len(payload)
                    self.stats.hops += 1
                out.append(Put(self.keys.ring(self.robot), payload))
            elif isinstance(e, Fetch):
                out += [Ask(self.keys.board(owner)) for owner in e.missing]
            elif isinstance(e, Log):
                out.append(Say(e.message, "ring", e.routine))
        return out

    def _rejected(self, now: float) -> list[Output]:
        """What intake rejected since last asked, as log lines (at most :data:`SAY_PER_SECOND`)."""
        fresh = self.intake.fresh
        out: list[Output] = []
        second, said = self._said_in
        if int(now) != second:
            second, said = int(now), 0
            if self._unsaid:
                out.append(Say(f"rejected {self._unsaid} more samples (not each said: too many)", "rejected"))
                self._unsaid = 0
        # Taken one by one: a control thread taking entries in (heard_entries) may add
        # reasons meanwhile, and a deque being added to cannot be iterated.
        while fresh:
            why = fresh.popleft()
            if said < SAY_PER_SECOND:
                hint = ""
                if UNDECLARED in why and not self._hinted:
                    self._hinted = True
                    hint = " (a teammate running another task? a team's robots all run the same one)"
                out.append(Say(f"rejected {why}{hint}", "rejected"))
                said += 1
            else:
                self._unsaid += 1
        self._said_in = (second, said)
        return out

    # -- inputs -----------------------------------------------------------------------------------
    def heard(self, key: str, payload: bytes, kind: str, now: float) -> list[Output]:
        """One sample from the network: merge it, feed it to the ring, or reject it."""
        heard = self.intake.take(key, payload, kind)
        bb = self.bb
        out: list[Output] = []
        if isinstance(heard, HeardAlive):
            out = self._ring(self.ring.membership(heard.robot, heard.alive, now, bb.version_vector(), bb.seq))
            # Behaviors learn who is gone through the board, like everything else.
            bb.update("team/alive", sorted(self.ring.alive), "membership")
        elif isinstance(heard, HeardEntry):
            out = self._entry(key, heard.entry)
            if heard.entry.owner != self.robot and self.ring.awaiting is not None:
                # holding the token, waiting for entries like this
                out = self._ring(self.ring.arrived(now, bb.version_vector(), bb.seq))
        elif isinstance(heard, HeardRing):
            out = self._ring(self.ring.receive(heard.message, now, bb.version_vector(), bb.seq))
        return self._rejected(now) + out

    def _entry(self, key: str, e: Entry) -> list[Output]:
        """A board entry heard: merged, or (under our own name) checked for forgery."""
        if e.owner == self.robot:
            return self._own_echo(e)
        for _, why in self.bb.merge([e]).rejected:
            self.intake.reject(f"{key}: {why}")
        return []

    def heard_entries(self, samples: Iterable[tuple[str, bytes, str]]) -> list[Output]:
        """Samples (key, payload, kind) of board keys taken into the board without the ring.

        For a driver taking teammates' entries in off the network's thread (between its
        robot's control cycles), while that thread may be feeding :meth:`heard_ring` at
        the same time: the ring is not touched, and rejections are said at the next
        :meth:`heard_all` or :meth:`tick`. A holder waiting for entries goes on at its next
        :meth:`tick`. A sample of another kind of key is refused (a driver's mistake).
        Returns what to say about entries forged under our name.
        """
        out: list[Output] = []
        for key, payload, kind in samples:
            heard = self.intake.take(key, payload, kind)
            if isinstance(heard, HeardEntry):
                out += self._entry(key, heard.entry)
            elif heard is not None:
                self.intake.reject(f"{key}: not a board entry, taken as one")
        return out

    def heard_ring(self, key: str, payload: bytes, now: float) -> list[Output]:
        """A sample of a ring key, taken without touching the board, so a driver need not
        wait for the control cycle to let the board go: a token for us is announced at
        once, and whether we hold what it speaks of is decided with the board, at the
        next :meth:`tick` or entry heard. Any other sample is refused (a driver's mistake)."""
        heard = self.intake.take(key, payload)
        out: list[Output] = []
        if isinstance(heard, HeardRing):
            out = self._ring(self.ring.receive(heard.message, now, None, None))
        elif heard is not None:
            self.intake.reject(f"{key}: not a ring message, taken as one")
        return self._rejected(now) + out

    def heard_all(self, samples: Iterable[tuple[str, bytes, str]], now: float) -> list[Output]:
        """Samples (key, payload, kind) in the order given (see :func:`ring_first`)."""
        out: list[Output] = []
        for key, payload, kind in samples:
            out += self.heard(key, payload, kind, now)
        return out

    def _own_echo(self, e: Entry) -> list[Output]:
        """An entry under our own name: our publication coming back, or somebody forging it.

        A forger's entry with a higher seq would shadow our later writes on every teammate's
        board; we rewrite the true entry above it, so they converge back at our next turn.
        """
        if not self.bb.forged(e):
            return []
        self.stats.forged += 1
        self.bb.reassert(e.path, above=e.seq)
        return [Say(f"an entry under my name that I did not write: {e.path} seq {e.seq}; "
                    f"republishing mine above it", "forged")]

    def tick(self, now: float) -> list[Output]:
        """Time passes: the ring's timers (and rejections not said yet, see :meth:`heard_entries`)."""
        bb = self.bb
        return self._rejected(now) + self._ring(self.ring.tick(now, bb.version_vector(), bb.seq))

    def fetched(self, replies: Iterable[tuple[str, bytes]], now: float) -> list[Output]:
        """The replies to an :class:`Ask` (possibly none: the asking gave up)."""
        got = [e for e in self.intake.entries(replies, "fetch") if e.owner != self.robot]
        bb = self.bb
        for _, why in bb.merge(got).rejected:
            self.intake.reject(f"fetch: {why}")
        return self._rejected(now) + self._ring(self.ring.fetched(now, bb.version_vector(), bb.seq))

    # -- answers and timing ---------------------------------------------------------------------
    def answer(self, selector: str) -> list[tuple[str, bytes]]:
        """The board queryable: every entry we hold that ``selector`` matches (own and teammates')."""
        out = []
        for e in self.bb.snapshot():
            key = self.keys.entry(e.owner, e.path)
            if intersects(selector, key):
                out.append((key, encode_entry(e)))
        return out

    def next_deadline(self, now: float) -> float:
        """When :meth:`tick` next has something to do (``now`` if at once)."""
        return self.ring.next_deadline(now, self.bb.seq)
