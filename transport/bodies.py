"""Simulated bodies over Zenoh: a server answering body requests, and a Body that asks it.

``collective world`` (and ``collective sim``'s world process) answers queries on
``collective/T/R/body/<op>`` for each simulated robot R through a pure handler (see
:class:`collective.sim.service.WorldService`); a robot process drives its
:class:`RemoteBody` through the same Body interface a BrainStem body implements. One
``sense`` query per cycle returns all readings; a re-read (a zero-misread retry) is a
single ping.
"""

from __future__ import annotations

import logging
import time
from typing import Any, Callable

import zenoh

from collective.body import BodyError, BodyInterrupted, BodySpec, MoveResult
from collective.heading import SIDES, Heading
from collective.text import failure
from collective.transport.codec import ENCODING, CodecError, decode, encode
from collective.transport.keys import KeySpaceError, TeamKeys

log = logging.getLogger(__name__)
#: How many requesters' last rejection a world remembers, to say each once.
SAID_KEPT = 256

#: How many times a motion is asked for before the body gives up (same id each time).
MOTION_TRIES = 3
#: Answers ``(robot, op, args)``; raises ``ValueError``/``KeyError`` for a bad request.
Handler = Callable[[str, str, dict[str, Any]], Any]


class BodyTimeout(BodyError):
    """The world did not answer a body request in time, or refused it."""


class BodyRefused(BodyTimeout):
    """The world answered a body request with a refusal (a motion refused was not made)."""


class BodyServer:
    """The world's queryable for every body of a team."""

    def __init__(self, session: zenoh.Session, keys: TeamKeys, handler: Handler) -> None:
        self.keys, self._handler = keys, handler
        self.rejected = 0
        # What was said of each requester: a robot the world does not serve asks again
        # and again while it waits, and one warning says it (bounded: a rogue may ask as many).
        self._said: dict[str, str] = {}
        self._queryable = session.declare_queryable(keys.body("*"), self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            robot, kind, op = self.keys.parse(str(query.selector.key_expr))
            if kind != "body":
                raise KeySpaceError(f"{query.selector} is not a body request")
            args = decode(query.payload.to_bytes()) if query.payload is not None else {}
            if not isinstance(args, dict):
                raise CodecError("body request must be a map")
            result = self._handler(robot, op, args)
            query.reply(str(query.selector.key_expr), encode(result), encoding=ENCODING)
        except Exception as err:  # anything at all: the robot must hear a refusal, not a silence
            bug = not isinstance(err, (KeySpaceError, CodecError, ValueError, TypeError, KeyError))
            why = failure(err) if bug else str(err)
            self.rejected += 1
            asker = str(query.selector.key_expr).rsplit("/", 1)[0]
            if self._said.get(asker) != why:
                if len(self._said) >= SAID_KEPT:
                    self._said.clear()
                self._said[asker] = why
                if bug:  # the world's own: its traceback, once too
                    log.error("world failed on %s", query.selector, exc_info=err)
                log.warning("world rejected %s: %s (said once while it goes on)", query.selector, why)
            else:
                log.debug("world rejected %s: %s", query.selector, why)
            query.reply_err(encode({"error": why}), encoding=ENCODING)

    def close(self) -> None:
        self._queryable.undeclare()

    def __enter__(self) -> BodyServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RemoteBody:
    """A Body whose sensors and motors are a world server's simulated ones."""

    def __init__(self, session: zenoh.Session, keys: TeamKeys, robot: str, timeout: float = 2.0) -> None:
        self.session, self.keys, self.robot, self.timeout = session, keys, robot, timeout
        self._sense: dict[str, Any] | None = None
        self._fresh: set[str] = set()
        # Motions carry an id, so one whose reply was lost can be asked again safely.
        # It starts from the clock: a restarted robot never reuses a previous life's ids.
        self._motion = time.time_ns()
        #: The motion (op and arguments) asked for under the current id and not answered
        #: yet: the world may have made it, so it is asked again (``settle``) before anything else.
        self._unsettled: tuple[str, dict[str, Any]] | None = None
        self._interrupted = False

    def interrupt(self) -> None:
        """The robot is stopping: every later request fails at once (a simulated body's
        treads stop with its motion; there is nothing to wait for)."""
        self._interrupted = True

    def _ask(self, op: str, **args: Any) -> Any:
        if self._interrupted:
            raise BodyInterrupted(f"{op}: the robot is stopping")
        for reply in self.session.get(self.keys.body(self.robot, op), payload=encode(args),
                                      encoding=ENCODING, timeout=self.timeout):
            if reply.ok is not None:
                return decode(reply.ok.payload.to_bytes())
            if reply.err.encoding == ENCODING:  # the world's own word (Zenoh says "Timeout" as a string)
                raise BodyRefused(f"world refused {op}: {_refusal(reply.err.payload.to_bytes())}")
            break
        raise BodyTimeout(f"no answer from the world to {op} within {self.timeout} s")

    def begin_cycle(self) -> None:
        """A new control cycle: fetch all of its readings at once, now (before the board lock)."""
        self._sense = self._ask("sense")
        self._fresh = set(SIDES)

    def _readings(self) -> dict[str, Any]:
        if self._sense is None:
            self.begin_cycle()
        return self._sense  # type: ignore[return-value]

    def sonar(self, side: str) -> int:
        readings = self._readings()
        if side in self._fresh:
            self._fresh.discard(side)
            return int(readings["sonar"][SIDES.index(side)])
        return int(self._ask("sonar", side=side))  # a re-read: ping again

    def light(self, side: str) -> int:
        return int(self._readings()["light"][SIDES.index(side)])

    def compass(self) -> float:
        if self._sense is None:
            return float(self._ask("compass"))  # after a motion: just the compass
        return float(self._sense["compass"])

    def _move(self, op: str, **args: Any) -> MoveResult:
        self._motion += 1
        self._sense = None
        self._unsettled = (op, args)
        for _ in range(MOTION_TRIES - 1):
            try:
                return self._moved()
            except BodyRefused:
                raise
            except BodyTimeout:
                log.warning("%s: no answer to %s, asking again", self.robot, op)
        return self._moved()  # the last try's timeout reaches the caller, the motion unsettled

    def _moved(self) -> MoveResult:
        """Ask for the unsettled motion under its id; settled once the world answers."""
        op, args = self._unsettled  # type: ignore[misc]
        try:
            ok, pulses, detail = self._ask(op, id=self._motion, **args)
        except BodyRefused:
            self._unsettled = None  # refused: not made
            raise
        self._unsettled = None
        return MoveResult(bool(ok), int(pulses), str(detail))

    def settle(self) -> MoveResult | None:
        """How the last motion went, if no try of it was answered (``None``: every motion
        was). It is asked for once more under its id: a world that made it says how it
        went, and one that never heard of it makes it now, so either way the robot learns
        where its body is. The readings of this cycle are fetched again after it (they may
        be from before the motion). Raises :class:`BodyTimeout` while the world does not answer.
        """
        if self._unsettled is None:
            return None
        self._sense = None
        return self._moved()

    def forward(self, anchor: str | None) -> MoveResult:
        return self._move("forward", anchor=anchor)

    def turn(self, direction: int) -> MoveResult:
        return self._move("turn", direction=direction)

    def stop(self) -> None:
        self._ask("stop")

    def pose(self) -> tuple[int, int, Heading]:
        """Where the simulator has this robot (a restarted robot process starts from it).
        The answer settles a motion no try of which was answered: the pose says how it
        went, and a world started since, which never heard of it, must not make it now
        from the pose it gives."""
        x, y, h = self._ask("pose")
        self._unsettled = None
        return int(x), int(y), Heading(int(h))

    def wait_for_world(self, patience: float | None = None, stopping: Any = None) -> BodySpec | None:
        """Ask for this body's spec until the world answers: it may start after us, and its
        queryable reaches us a moment after the link does. Says once that it is waiting.
        Raises :class:`BodyTimeout` after ``patience`` seconds (default: never); ``None``
        if ``stopping`` (an event) is set meanwhile."""
        start = time.monotonic()
        said = ""
        while True:
            try:
                return self.spec()
            except BodyTimeout as err:
                waited = time.monotonic() - start
                if patience is not None and waited >= patience:
                    raise
                if isinstance(err, BodyRefused) and said != str(err):
                    # A world is there, and says why not (it serves other robots, say).
                    said = str(err)
                    log.warning("%s: %s (is %s among the robots that world serves?); waiting for one that does",
                                self.robot, err, self.robot)
                elif waited > 2.0 and not said:
                    said = "waiting"
                    log.warning("%s: waiting for a world to serve its body (collective world --team %s)",
                                self.robot, self.keys.team)
                if stopping is not None and stopping.wait(0.1):
                    return None
                if stopping is None:
                    time.sleep(0.1)

    def spec(self) -> BodySpec:
        """What the world says this body is (cell size, sonar and light reach)."""
        return BodySpec.from_wire(self._ask("spec"))


def _refusal(payload: bytes) -> str:
    """What a world's refusal says (``{"error": ...}``), or its bytes if it is not that."""
    try:
        said = decode(payload)
    except CodecError:
        return repr(payload)
    return str(said["error"]) if isinstance(said, dict) and "error" in said else repr(said)
