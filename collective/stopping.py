"""SIGINT and SIGTERM as an event that long-running commands check at safe points.

Raising ``KeyboardInterrupt`` wherever a signal lands can cut a clean-up in half (a
session opened but not yet guarded, children terminated but not waited for), and a
process that leaves a Zenoh session open never exits. A command that declares itself
:attr:`Stop.graceful` is told instead, and finishes its current step, cleans up within
its bounds and exits; short commands keep Ctrl-C's usual ``KeyboardInterrupt``.
"""

from __future__ import annotations

import signal
import threading
from typing import Callable


class CycleInterrupted(KeyboardInterrupt):
    """A stop signal cut a robot's cycle short where it was: it had run too long to come
    back and see the stop (a local team's ``interrupt_stuck``). The run had begun."""


class Stop:
    """The signals a process was asked to stop by, and what to do when one comes."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum: int | None = None
        #: When false (the default), the first signal raises ``KeyboardInterrupt`` as usual.
        self.graceful = False
        self._callbacks: list[Callable[[], None]] = []
        self._handling = False
        self._signalled = False

    @classmethod
    def install(cls) -> Stop:
        """A stop for this process's SIGINT and SIGTERM (call from the main thread)."""
        stop = cls()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, stop._handle)
        return stop

    def _handle(self, signum: int, frame: object) -> None:
        self.signum = signum
        # A second signal can land inside this handler (Ctrl-C twice; a group kill of a
        # process under `timeout`, which forwards it), while a callback holds a lock:
        # taking it again would block the main thread for good. The first one is stopping.
        if self._handling:
            return
        self._handling = True
        try:
            first = not self._signalled
            self._signalled = True
            if first:
                # Event.set takes the event's lock, and the main thread this handler runs
                # on may hold it at this very moment (inside Event.wait, between two of its
                # bytecodes): set it from a thread of its own, which waits for the lock.
                threading.Thread(target=self.event.set, name="stop", daemon=True).start()
            if not self.graceful:
                if first:
                    raise KeyboardInterrupt
                return
            for callback in list(self._callbacks):
                callback()
        finally:
            self._handling = False

    def code(self) -> int:
        """The exit code of a command the signal interrupted: 128 plus its number, as a
        shell reports a process the signal ended (130 for Ctrl-C, 143 for SIGTERM)."""
        return 128 + (self.signum or signal.SIGINT)

    def on_stop(self, callback: Callable[[], None]) -> None:
        """Call ``callback`` when a signal comes, from the signal handler: keep it quick and
        thread-safe (set flags, interrupt a body, hand work to a loop)."""
        self._callbacks.append(callback)
        if self.is_set():
            callback()

    def is_set(self) -> bool:
        """Whether a signal has come."""
        return self._signalled or self.event.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait up to ``timeout`` seconds (``None``: for ever) for a signal; whether one came."""
        return self.event.wait(timeout)
