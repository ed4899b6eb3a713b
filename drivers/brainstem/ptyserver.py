"""Emulated BrainStems served on real pty pairs, all from one thread.

Each stem gets ``os.openpty()``; a host opens the slave's path (``/dev/pts/N``) with
pyserial exactly as it would open ``/dev/ttyS0``. The server keeps the slave open itself
so the master never reads EIO between clients, and writes without blocking: when nobody
reads, the pty's buffer fills and bytes are dropped, as on a real line nobody listens to.

Each stem runs on its own :class:`~collective.drivers.brainstem.clock.Clock`. On a
:class:`~collective.drivers.brainstem.clock.VirtualClock`, :meth:`PtyServer.far_end`
gives that clock its handshake: it compares what the host's link wrote and took in with
what this server passed to and from the stem, and wakes the server when the time moves.
"""

from __future__ import annotations

import logging
import os
import selectors
import threading
import tty
from collections.abc import Sequence
from types import TracebackType
from typing import Protocol

from collective.drivers.brainstem.clock import REAL_TIME, Clock
from collective.drivers.brainstem.emulator import EmulatedStem

log = logging.getLogger(__name__)

#: Longest the server sleeps without looking at its stems' timers.
MAX_WAIT_S = 0.05


class HostCounters(Protocol):
    """The host side's byte counts (a link's :class:`~collective.drivers.brainstem.link.LinkStats`)."""

    bytes_out: int
    bytes_in: int


class _PtyFarEnd:
    """One stem on its pty, as its virtual clock's handshake sees it."""

    def __init__(self, server: PtyServer, index: int, host: HostCounters) -> None:
        self.server, self.index, self.host = server, index, host

    def caught_up(self, now: float) -> bool:
        server, i = self.server, self.index
        with server.lock:
            stem = server.stems[i]
            return (stem.bytes_received == self.host.bytes_out
                    and server.delivered[i] == self.host.bytes_in
                    and stem.next_deadline() > now)

    def next_event(self) -> float:
        with self.server.lock:
            return self.server.stems[self.index].next_deadline()

    def wake(self) -> None:
        self.server.wake()


class PtyServer:
    """Serves each stem on its own pty until :meth:`close`; use it as a context manager."""

    def __init__(self, stems: list[EmulatedStem], clocks: Sequence[Clock] | None = None) -> None:
        self.stems = stems
        self.clocks = list(clocks) if clocks is not None else [REAL_TIME] * len(stems)
        if len(self.clocks) != len(stems):
            raise ValueError(f"{len(stems)} stems need as many clocks, not {len(self.clocks)}")
        #: Held while a stem is fed or polled, so a handshake never sees it half done.
        self.lock = threading.Lock()
        #: Bytes written to each pty (what its host can have read).
        self.delivered = [0] * len(stems)
        self._pairs: list[tuple[int, int]] = []
        self.paths: list[str] = []
        for _ in stems:
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            self._pairs.append((master, slave))
            self.paths.append(os.ttyname(slave))
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="brainstem-pty", daemon=True)

    def start(self) -> PtyServer:
        """Start serving; returns self."""
        self._thread.start()
        return self

    def __enter__(self) -> PtyServer:
        return self.start()

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def far_end(self, index: int, host: HostCounters) -> _PtyFarEnd:
        """Stem ``index`` for a :class:`VirtualClock` to handshake with; ``host`` counts its link's bytes."""
        return _PtyFarEnd(self, index, host)

    def wake(self) -> None:
        """Look at the stems now (their time has moved)."""
        try:
            os.write(self._wake_w, b"x")
        except BlockingIOError:
            pass   # the pipe is full of wake-ups already

    def close(self) -> None:
        """Stop the thread and close every pty."""
        self._stop.set()
        self.wake()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        for master, slave in self._pairs:
            os.close(master)
            os.close(slave)
        os.close(self._wake_r)
        os.close(self._wake_w)
        self._pairs = []

    def serve_forever(self) -> None:
        """Serve on the calling thread until :meth:`close` is called from elsewhere."""
        self._run()

    def _run(self) -> None:
        selector = selectors.DefaultSelector()
        for i, (master, _) in enumerate(self._pairs):
            selector.register(master, selectors.EVENT_READ, i)
        selector.register(self._wake_r, selectors.EVENT_READ, None)
        try:
            while not self._stop.is_set():
                with self.lock:
                    wait = min(s.next_deadline() - c.now() for s, c in zip(self.stems, self.clocks))
                for key, _ in selector.select(min(max(wait, 0.0), MAX_WAIT_S)):
                    try:
                        data = os.read(key.fd, 4096)   # from a pty, or wake-ups to drain
                    except (BlockingIOError, InterruptedError):
                        continue
                    if key.data is not None:
                        with self.lock:
                            self.stems[key.data].receive(data, self.clocks[key.data].now())
                for i, ((master, _), stem, clock) in enumerate(zip(self._pairs, self.stems, self.clocks)):
                    with self.lock:
                        out = stem.poll(clock.now())
                        if out:
                            self.delivered[i] += self._write(master, out)
        finally:
            selector.close()

    def _write(self, fd: int, data: bytes) -> int:
        try:
            written = os.write(fd, data)
        except BlockingIOError:
            written = 0
        if written < len(data):
            log.debug("pty full: dropped %d bytes", len(data) - written)
        return written
