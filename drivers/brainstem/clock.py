"""The time a BrainStem host and its emulated far end share.

A real robot lives in real time: :data:`REAL_TIME` is ``time.monotonic`` and
``time.sleep``, and it is every driver's default. An emulated robot can instead live on
a :class:`VirtualClock`, which moves only when the host sleeps (a drive pulse, an SRF08's
ranging) and then jumps, so where the robot ends up depends on the commands it was sent
and never on how busy the machine running it is.

The jump must not overtake bytes still in flight: a servo-set packet the host wrote just
before a pulse's sleep has to reach the emulator, stamped with the time before the jump,
or the pulse would be lost or doubled. So before each step the clock waits (in wall
time, bounded) for its :class:`FarEnd` to report that everything sent either way has
been taken in and acted on; then it steps to the earlier of the sleep's end and the
emulator's next event (a heartbeat), so the host can answer each event before the
next one falls due, as it would in real time.

Every sleep takes a ``cancel`` event: a robot that is stopping sets it, and a sleep in
progress (a drive pulse, a ranging, a handshake waiting for the emulator) ends at once
with :class:`~collective.drivers.brainstem.errors.BodyStopped`, as does every later one.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Protocol

from collective.drivers.brainstem.errors import BodyStopped, LinkDownError

#: Longest the clock waits in wall time for the far end to catch up before giving up.
HANDSHAKE_S = 10.0
#: The handshake polls the far end this often at most (it starts faster).
POLL_S = 0.002
#: How often a sleeper waiting for the lock (another thread is sleeping) looks at its cancel event.
CANCEL_POLL_S = 0.05
#: Steps one sleep may take (each step is one emulator event, a heartbeat at most every
#: second of emulated time, so even a very long sleep needs few).
MAX_STEPS = 100_000


class Clock(Protocol):
    """What the drivers need of time."""

    def now(self) -> float:
        """Seconds, from an arbitrary origin."""
        ...

    def sleep(self, seconds: float, cancel: threading.Event | None = None) -> None:
        """Let ``seconds`` pass; raise :class:`BodyStopped` as soon as ``cancel`` is set."""
        ...


def _stopped(cancel: threading.Event | None) -> None:
    if cancel is not None and cancel.is_set():
        raise BodyStopped("the body was interrupted")


class RealTime:
    """The wall clock: what hardware lives in."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float, cancel: threading.Event | None = None) -> None:
        if cancel is None:
            time.sleep(max(seconds, 0.0))
        elif cancel.wait(max(seconds, 0.0)):
            _stopped(cancel)


REAL_TIME = RealTime()


class FarEnd(Protocol):
    """The emulated end of a link, as a virtual clock's handshake sees it."""

    def caught_up(self, now: float) -> bool:
        """Whether every byte written either way has been taken in and acted on, and the
        emulator has nothing left to do at ``now``."""
        ...

    def next_event(self) -> float:
        """The time of the emulator's next event of its own (math.inf if none)."""
        ...

    def wake(self) -> None:
        """Tell whoever runs the emulator that the time has moved."""
        ...


class VirtualClock:
    """Emulated time for one host and its emulated stem; it moves only in :meth:`sleep`.

    Until :meth:`bind` gives it a far end it steps without a handshake (nothing to wait for).
    """

    def __init__(self, start: float = 0.0, handshake_s: float = HANDSHAKE_S) -> None:
        self._now = start
        self._far: FarEnd | None = None
        self._handshake_s = handshake_s
        # One sleeper at a time: two threads stepping one timeline would each see the
        # other's jumps as their own time passing.
        self._lock = threading.Lock()

    def bind(self, far: FarEnd) -> None:
        """Handshake with ``far`` before every step."""
        self._far = far

    def now(self) -> float:
        return self._now

    def sleep(self, seconds: float, cancel: threading.Event | None = None) -> None:
        """Let ``seconds`` of emulated time pass, event by event, each after the far end caught up.

        Raises :class:`LinkDownError` if the far end does not catch up within the
        handshake's wall-time bound (the emulator is gone or wedged), and
        :class:`BodyStopped` once ``cancel`` is set (time then stops where it was).
        """
        while not self._lock.acquire(timeout=CANCEL_POLL_S):
            _stopped(cancel)
        try:
            target = self._now + max(seconds, 0.0)
            for _ in range(MAX_STEPS):
                self._catch_up(cancel)
                if self._now >= target:
                    return
                upcoming = self._far.next_event() if self._far else math.inf
                # An event already due would have kept the far end from catching up; the
                # max() only guards against one that slipped in at this very instant.
                self._now = min(target, max(upcoming, self._now))
                if self._far:
                    self._far.wake()
            raise LinkDownError(f"{MAX_STEPS} emulator events within one sleep of {seconds} s")
        finally:
            self._lock.release()

    def _catch_up(self, cancel: threading.Event | None) -> None:
        _stopped(cancel)
        far = self._far
        if far is None:
            return
        deadline = time.monotonic() + self._handshake_s
        pause = 0.0
        while not far.caught_up(self._now):
            if time.monotonic() > deadline:
                raise LinkDownError(f"the emulated stem did not catch up within {self._handshake_s} s")
            if cancel is None:
                time.sleep(pause)
            elif cancel.wait(pause):
                _stopped(cancel)
            pause = min(POLL_S, pause * 2 or 0.0001)
