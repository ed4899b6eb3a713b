"""The token ring (README, "The token ring") as a sans-I/O state machine.

Messages, membership changes and clock ticks go in; effects come out (send this
token, announce that we took one, fetch missing entries, publish our own changes, log
this). The Zenoh edge only carries bytes; this module never touches a socket, and time
is whatever the caller says it is.

A robot holding the token: makes sure it has every entry up to the token's version
vector (fetching what is missing), publishes its own changes since its last turn, and
hands the token to the next robot in the order that is alive and not suspected, then
waits to see it taken. A successor whose liveliness is gone is skipped at once; one
that does not take the token within the hop timeout is suspected and skipped, until it
is heard from again. If nobody has seen the ring move for the loss timeout, the lowest
live robot issues a new token with a higher epoch (the next live robots follow, a loss
timeout apart, should it be hung). Pass wall-clock seconds as ``now``: a new epoch is
taken from the clock. Tokens are ordered by (epoch, seq,
holder): anything not newer than the newest a robot has seen is stale and dropped, and
a holder that sees a newer token give up its own, so two tokens never circulate long.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Union

from collective.blackboard import ID_PATTERN

VersionVector = dict[str, int]
#: Default hop timeout (corosync's Totem token is 1 s; a LAN hop takes a millisecond).
HOP_TIMEOUT = 0.25
#: A skipped robot is tried again after this many loss timeouts without news of it.
SUSPICION_LAPSES = 4
#: A holder with nothing new to publish keeps the token up to this long before passing
#: it on, so an idle team does not spin the token as fast as the network allows.
IDLE_HOLD = 0.005
#: Each rotation the token comes back with nothing published by anyone, a robot with
#: nothing new holds it twice as long as the last time, up to this (never less than
#: the idle hold): a finished team's token slows to a few turns a second instead of
#: keeping every robot busy, and the first news brings the pace back at the next turn.
IDLE_HOLD_MAX = 0.05
#: How long a holder missing entries the token says exist waits for them to arrive
#: before it asks for them. Entries travel on their owners' keys and the token on its
#: sender's, so under load the token often overtakes them by a few milliseconds; a
#: query would cost every teammate an answer, and the holder more time than waiting.
IN_FLIGHT = 0.05


class RingError(ValueError):
    """A ring message is malformed."""


@dataclass(frozen=True)
class Token:
    """The right to publish: who holds it, in which epoch, and what everyone had published."""

    team: str
    epoch: int
    seq: int
    holder: str
    order: tuple[str, ...]
    vv: dict[str, int]
    #: Each owner's board digest at its last turn (see Blackboard.digests).
    dg: dict[str, int] = field(default_factory=dict)
    #: Who handed it on. A token travels on its sender's own ring key, so a robot never
    #: writes into another's part of the key space (and access control can say so).
    sender: str = ""

    def to_wire(self) -> dict[str, Any]:
        return {"kind": "token", "team": self.team, "epoch": self.epoch, "seq": self.seq,
                "holder": self.holder, "sender": self.sender or self.holder, "order": list(self.order),
                "vv": dict(self.vv), "dg": dict(self.dg)}


@dataclass(frozen=True)
class Taken:
    """``by`` took the token ``(epoch, seq)``: the previous holder may stop waiting."""

    team: str
    epoch: int
    seq: int
    by: str

    def to_wire(self) -> dict[str, Any]:
        return {"kind": "taken", "team": self.team, "epoch": self.epoch, "seq": self.seq, "by": self.by}


Message = Union[Token, Taken]


def _int(value: Any, name: str) -> int:
    if type(value) is not int or value < 0 or value >= 2 ** 63:
        raise RingError(f"{name} must be a non-negative integer, got {value!r}")
    return value


def _id(value: Any, name: str) -> str:
    if not isinstance(value, str) or not ID_PATTERN.fullmatch(value):
        raise RingError(f"{name} {value!r} is not a robot id")
    return value


def message_from_wire(wire: Any) -> Message:
    """Validate a decoded ring message; raises :class:`RingError` saying what is wrong."""
    if not isinstance(wire, dict):
        raise RingError(f"ring message must be a map, got {type(wire).__name__}")
    kind = wire.get("kind")
    try:
        team, epoch, seq = _id(wire["team"], "team"), _int(wire["epoch"], "epoch"), _int(wire["seq"], "seq")
        if kind == "taken":
            return Taken(team, epoch, seq, _id(wire["by"], "by"))
        if kind != "token":
            raise RingError(f"unknown ring message kind {kind!r}")
        order = wire["order"]
        if not isinstance(order, list) or not order or len(order) > 256:
            raise RingError("token order must be a non-empty list")
        order_t = tuple(_id(r, "order member") for r in order)
        if len(set(order_t)) != len(order_t):
            raise RingError("token order repeats a robot")
        vv = wire["vv"]
        if not isinstance(vv, dict) or len(vv) > 256:
            raise RingError("token vv must be a map")
        clean_vv = {_id(r, "vv robot"): _int(s, "vv seq") for r, s in vv.items()}
        dg = wire.get("dg", {})
        if not isinstance(dg, dict) or len(dg) > 256:
            raise RingError("token dg must be a map")
        clean_dg = {_id(r, "dg robot"): _int(d, "dg digest") for r, d in dg.items()}
        holder, sender = _id(wire["holder"], "holder"), _id(wire["sender"], "sender")
        if holder not in order_t or sender not in order_t:
            raise RingError(f"holder {holder!r} or sender {sender!r} is not in the order")
        return Token(team, epoch, seq, holder, order_t, clean_vv, clean_dg, sender)
    except KeyError as missing:
        raise RingError(f"ring message lacks {missing}") from None


# -- effects ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class SendToken:
    """Put ``token`` on our own ring key (its holder, like everyone, watches all of them)."""

    token: Token


@dataclass(frozen=True)
class Announce:
    """Put ``taken`` on our own ring key."""

    taken: Taken


@dataclass(frozen=True)
class Fetch:
    """Ask the team for entries: per owner, everything above the sequence we have."""

    missing: dict[str, int]


@dataclass(frozen=True)
class PublishOwn:
    """Publish our own entries newer than ``since``."""

    since: int


@dataclass(frozen=True)
class Log:
    """Something a person should know (a skipped robot, a dropped token...); ``routine``
    when it is what a team does as it starts, not a fault got round."""

    message: str
    routine: bool = False


Effect = Union[SendToken, Announce, Fetch, PublishOwn, Log]


@dataclass
class RingStats:
    """What the ring measured from this robot's side."""

    hops: list[float] = field(default_factory=list)   # seconds from sending to seeing it taken
    turns: int = 0                                     # turns taken: publish, then pass on
    skipped: int = 0
    regenerated: int = 0
    dropped: int = 0


class Ring:
    """One robot's view of the token ring."""

    def __init__(self, team: str, me: str, order: list[str], hop_timeout: float = HOP_TIMEOUT,
                 loss_timeout: float | None = None, now: float = 0.0, idle_hold: float = IDLE_HOLD,
                 eager: bool = False, digests: Callable[[], dict[str, int]] | None = None,
                 in_flight: float = 0.0, idle_hold_max: float = IDLE_HOLD_MAX) -> None:
        if me not in order:
            raise ValueError(f"{me!r} is not in the ring order {order}")
        self.team, self.me, self.order = team, me, tuple(order)
        self.hop_timeout = hop_timeout
        self.idle_hold = idle_hold
        self.idle_hold_max = max(idle_hold, idle_hold_max)
        #: Rotations in a row the token came back with nothing new from anyone (IDLE_HOLD_MAX).
        self.quiet = 0
        self._handed_vv: VersionVector | None = None  # the version vector we last passed on
        #: How long to wait for missing entries before fetching them (0: fetch at once).
        self.in_flight = in_flight
        self._digests = digests  # our board's digests, when the caller keeps them
        self.held_since = now
        self.loss_timeout = loss_timeout if loss_timeout is not None else (len(order) + 1) * hop_timeout
        self.alive: set[str] = {me}
        self.suspected: dict[str, float] = {}  # robot -> when it was last skipped
        self.newest: tuple[int, int, str] = (0, 0, "")
        self.holding: Token | None = None
        self.fetching = False
        #: Holding, missing entries, and waiting for them until this time (see IN_FLIGHT).
        self.awaiting: float | None = None
        self.passing: tuple[Token, float, float] | None = None  # token, sent at, deadline
        # A team starting together has no token: with ``eager`` the lowest robot issues
        # the first one on its first tick instead of waiting out a loss timeout.
        self.last_activity = now - self.loss_timeout if eager else now
        self.published = 0
        #: Whether this robot has left the ring (see :meth:`leave`).
        self.away = False
        self.stats = RingStats()

    # -- inputs ------------------------------------------------------------------------------
    def membership(self, robot: str, alive: bool, now: float, have: VersionVector, own_seq: int) -> list[Effect]:
        """A liveliness token appeared or vanished."""
        if robot == self.me or robot not in self.order:
            return []
        if alive:
            self.alive.add(robot)
            self.suspected.pop(robot, None)
            return []
        self.alive.discard(robot)
        if self.passing and self.passing[0].holder == robot:
            self.stats.skipped += 1
            token = self.passing[0]
            self.passing = None
            return [Log(f"skipping {robot}: its liveliness lapsed while it held or took the token "
                        "(dead, hung or cut off)"),
                    *self._hand_on(token, now, own_seq)]
        holder = self.newest[2]
        if holder and holder != self.me and holder not in self.alive and self.holding is None \
                and self.passing is None and not self.away and self._live_position(now) == 0:
            # The newest token we know of is held by the dead: lost with them. The lowest
            # live robot need not wait out the loss timeout to be sure.
            return self._issue(now, have, own_seq,
                               f"{holder}'s liveliness lapsed while it held the token (dead, hung or cut off)")
        return []

    def leave(self) -> None:
        """This robot has left the ring (its liveliness is gone: its body faulted), while its
        process runs on and hears the ring: its teammates take it for dead and skip it, and
        it issues no token until it joins again. A teammate left alone holds the token and
        passes nothing on; that silence looked like a lost token, and the token issued then,
        newer, voided the lone teammate's own turn after turn."""
        self.away = True

    def join(self, now: float) -> None:
        """Back in the ring: it may issue tokens again, after a loss timeout of silence."""
        self.away = False
        self.last_activity = now

    def receive(self, message: Message, now: float, have: VersionVector | None, own_seq: int | None) -> list[Effect]:
        """A ring message seen on any robot's ring key (we watch the whole team's).

        ``have`` and ``own_seq`` may be ``None`` when the board is not at hand: a token
        for us is then announced at once, and whether we have what it speaks of is
        decided at the next :meth:`tick` or :meth:`arrived` (waiting for entries in
        flight as usual).
        """
        if message.team != self.team:
            return [Log(f"dropped a ring message of team {message.team!r}")]
        if isinstance(message, Taken):
            if message.by in self.order and message.by != self.me:
                self.suspected.pop(message.by, None)  # heard from again: re-admitted
            self.last_activity = now
            if self.passing and _key(self.passing[0]) == (message.epoch, message.seq, message.by):
                self.stats.hops.append(now - self.passing[1])
                self.passing = None
            self._note((message.epoch, message.seq, message.by))
            return []
        rank = _key(message)
        if message.epoch < self.newest[0]:
            self.stats.dropped += 1
            return [Log(f"dropped a token of old epoch {message.epoch} (now {self.newest[0]})")]
        if rank <= self.newest:
            if rank < self.newest:
                self.stats.dropped += 1
            return []  # seen already (our own send echoing back), or superseded
        self.last_activity = now
        self._note(rank)
        if message.holder != self.me:
            return []
        self.holding = message
        self.held_since = now
        self._came_back(message.vv)
        effects: list[Effect] = [Announce(Taken(self.team, message.epoch, message.seq, self.me))]
        if have is None or own_seq is None:
            self.awaiting = now + self.in_flight
            return effects
        missing = self._missing(message, have)
        if missing and self.in_flight > 0:
            self.awaiting = now + self.in_flight
            return effects  # see arrived and tick
        if missing:
            self.fetching = True
            return effects + [Fetch(missing)]
        if own_seq == self.published:
            return effects  # nothing new yet: hold on (see tick)
        return effects + self._finish_turn(now, have, own_seq)

    def _missing(self, token: Token, have: VersionVector) -> dict[str, int]:
        """Per owner, the seq we hold where ``token`` says its owner has published more
        (0: fetch the owner whole, its digest says a version in the middle is missing)."""
        missing = {r: have.get(r, 0) for r, s in token.vv.items() if r != self.me and s > have.get(r, 0)}
        if self._digests is not None:
            ours = self._digests()
            for r, d in token.dg.items():
                # Up to the owner's newest seq, yet not the same entries: an update in the
                # middle went missing (a partition, a dropped sample). Fetch the owner whole.
                if r != self.me and r not in missing and have.get(r, 0) == token.vv.get(r, 0) \
                        and ours.get(r, 0) != d:
                    missing[r] = 0
        return missing

    def arrived(self, now: float, have: VersionVector, own_seq: int) -> list[Effect]:
        """Entries came in while we hold the token waiting for some: go on if they were the ones."""
        if self.awaiting is None or self.holding is None or self._missing(self.holding, have):
            return []
        self.awaiting = None
        if own_seq == self.published:
            return []
        return self._finish_turn(now, have, own_seq)

    def fetched(self, now: float, have: VersionVector, own_seq: int) -> list[Effect]:
        """The entries asked for with :class:`Fetch` are in (or the asking gave up)."""
        if not self.fetching or self.holding is None:
            return []
        self.fetching = False
        if own_seq == self.published:
            return []
        return self._finish_turn(now, have, own_seq)

    def tick(self, now: float, have: VersionVector, own_seq: int) -> list[Effect]:
        """Time passes: hop timeouts, token loss, and a lone robot's turns."""
        if self.awaiting is not None and self.holding is not None:
            missing = self._missing(self.holding, have)
            if missing and now < self.awaiting:
                return []
            self.awaiting = None
            if missing:  # they did not come: ask for them
                self.fetching = True
                return [Fetch(missing)]
        if self.passing and now >= self.passing[2]:
            token = self.passing[0]
            self.passing = None
            self.suspected[token.holder] = now
            self.stats.skipped += 1
            return [Log(f"skipping {token.holder}: it did not take the token within "
                        f"{self.hop_timeout * 1000:.0f} ms"), *self._hand_on(token, now, own_seq)]
        silence = now - self.last_activity
        if self.holding is None and self.passing is None and not self.away and silence >= self.loss_timeout:
            # The lowest live robot issues a new token; the next ones wait one more loss
            # timeout each, in case the lowest is hung rather than dead.
            if silence >= (self._live_position(now) + 1) * self.loss_timeout:
                return self._issue(now, have, own_seq, "token lost")
        if self.holding is not None and not self.fetching and \
                (own_seq > self.published or now - self.held_since >= self.hold):
            # Something new to publish, or held long enough: pass it on. Alone in the
            # ring, this is also how the lone robot keeps taking turns.
            return self._finish_turn(now, have, own_seq)
        return []

    def due(self, now: float, within: int = 1) -> bool:
        """Whether this robot holds the token or is, as far as it knows, at most ``within``
        hops from being handed it (the next, with 1): a driver gets what its turn needs
        ready."""
        if self.holding is not None:
            return True
        holder = self.newest[2]
        if not holder or holder == self.me or holder not in self.order:
            return False
        for _ in range(within):
            holder = self._successor(holder, now)
            if holder is None:
                return True  # we come next (or nobody else may take it)
        return False

    @property
    def hold(self) -> float:
        """How long a holder with nothing new keeps the token now (see :data:`IDLE_HOLD_MAX`)."""
        return min(self.idle_hold * 2 ** min(self.quiet, 32), self.idle_hold_max)

    def _came_back(self, vv: VersionVector) -> None:
        """The token is ours again, with ``vv``: a quiet rotation if nobody published since
        we passed it on."""
        self.quiet = self.quiet + 1 if vv == self._handed_vv else 0

    def live(self, now: float) -> int:
        """How many robots the token goes round now: this one, and the live teammates not
        suspected of being gone."""
        return sum(1 for r in self.order if r == self.me or (r in self.alive and not self._suspect(r, now)))

    def next_deadline(self, now: float, own_seq: int) -> float:
        """The earliest time :meth:`tick` may act (``now`` when it would act at once), so a
        driver can sleep until then instead of polling."""
        if self.holding is not None:
            if self.fetching:
                return now + self.hop_timeout  # the fetch's own answer wakes us first
            if self.awaiting is not None:
                return self.awaiting
            return now if own_seq > self.published else self.held_since + self.hold
        if self.passing is not None:
            return self.passing[2]
        if self.away:
            return float("inf")  # no token to issue: only news wakes us
        return self.last_activity + (self._live_position(now) + 1) * self.loss_timeout

    # -- internals ---------------------------------------------------------------------------
    def _issue(self, now: float, have: VersionVector, own_seq: int, why: str) -> list[Effect]:
        """Issue a new token, of a new epoch, to ourselves."""
        self.last_activity = now
        self.stats.regenerated += 1
        # An epoch from the clock is newer than any a robot that just (re)started could
        # have missed, so its token is never taken for a stale one.
        epoch = max(self.newest[0] + 1, int(now * 1000))
        token = Token(self.team, epoch, 1, self.me, self.order, dict(have))
        # Before any token was heard (a team starting), none was lost: the first is issued.
        first = not self.newest[0]
        said = "no token yet: issuing the first" if first else f"{why}: issuing a new one"
        return [Log(f"{said}, epoch {token.epoch}", routine=first), *self.receive(token, now, have, own_seq)]

    def _note(self, rank: tuple[int, int, str]) -> None:
        if rank > self.newest:
            self.newest = rank
        if self.holding is not None and rank > _key(self.holding):
            self.holding, self.fetching, self.awaiting = None, False, None  # a newer token: ours is void
        if self.passing and rank > _key(self.passing[0]) and rank[2] != self.passing[0].holder:
            self.passing = None  # the ring moved on without our successor's "taken"

    def _finish_turn(self, now: float, have: VersionVector, own_seq: int) -> list[Effect]:
        token = self.holding
        assert token is not None
        self.stats.turns += 1
        effects: list[Effect] = []
        if own_seq > self.published:
            effects.append(PublishOwn(self.published))
            self.published = own_seq
        vv = {r: max(token.vv.get(r, 0), have.get(r, 0)) for r in {*token.vv, *have}}
        vv[self.me] = own_seq
        dg = dict(token.dg)
        if self._digests is not None:
            dg[self.me] = self._digests().get(self.me, 0)
        self.holding = Token(token.team, token.epoch, token.seq, token.holder, token.order, vv, dg)
        self.last_activity = now
        return effects + self._hand_on(self.holding, now, own_seq)

    def _hand_on(self, token: Token, now: float, own_seq: int) -> list[Effect]:
        """Pass ``token`` (held or bounced back) to the next candidate after its holder."""
        successor = self._successor(token.holder, now)
        if successor is None:
            # Nobody else to take it: we hold it ourselves (alone, a turn with nothing
            # new is a quiet rotation).
            self._came_back(token.vv)
            self._handed_vv = token.vv
            self.holding = Token(token.team, token.epoch, token.seq, self.me, token.order, token.vv, token.dg)
            self.last_activity = self.held_since = now
            return []
        self._handed_vv = token.vv
        nxt = Token(token.team, token.epoch, max(token.seq, self.newest[1]) + 1, successor,
                    token.order, dict(token.vv), dict(token.dg), self.me)
        self.holding = None
        self.passing = (nxt, now, now + self.hop_timeout)
        self._note(_key(nxt))
        return [SendToken(nxt)]

    def _successor(self, after: str, now: float) -> str | None:
        """The first robot after ``after`` in the order that may take the token; ``None``
        when that would be this robot itself (it keeps the token)."""
        n = len(self.order)
        start = self.order.index(after)
        for i in range(1, n + 1):
            candidate = self.order[(start + i) % n]
            if candidate == self.me:
                return None
            if candidate in self.alive and not self._suspect(candidate, now):
                return candidate
        return None

    def _suspect(self, robot: str, now: float) -> bool:
        """Whether ``robot`` is skipped; suspicion lapses so a slow robot gets another try."""
        since = self.suspected.get(robot)
        if since is None:
            return False
        if now - since >= SUSPICION_LAPSES * self.loss_timeout:
            del self.suspected[robot]
            return False
        return True

    def _live_position(self, now: float) -> int:
        """How many live robots come before this one in the order."""
        ahead = self.order[:self.order.index(self.me)]
        return sum(1 for r in ahead if r in self.alive and not self._suspect(r, now))


def _key(token: Token) -> tuple[int, int, str]:
    """The total order of tokens: epoch, then seq, then holder id (ties are impossible
    within one epoch unless two robots both issued a token)."""
    return token.epoch, token.seq, token.holder
