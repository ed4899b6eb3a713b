"""The host's end of a BrainStem serial link, over anything pyserial opens.

``serial.serial_for_url`` means a real port (``/dev/ttyS0``), a pty (``/dev/pts/N``) or
a URL handler (``brainstem://tabletop?robot=1``) all work the same. A reader thread
decodes everything the stem sends: it answers heartbeats at once (the router takes the
link for down if an echo is late, and a host busy sleeping through a drive pulse must not
let that happen) and hands every other packet to whoever is waiting for a reply.

Requests are one at a time, as the SDK's were: send, wait for the reply that matches,
resend a bounded number of times, then raise a typed error - :class:`NotFoundError` if
the router reported an IIC no-ack, :class:`BadLengthError` if replies came back malformed,
:class:`LinkDownError` if the stem has said nothing at all (not even a heartbeat) for
``link_down_s``, else :class:`ReplyTimeoutError`.

Waits that stand for time passing at the robot (an SRF08's ranging, the resync's quiet
flush, the body's drive pulses) go through :meth:`Link.sleep` on the link's
:class:`~collective.drivers.brainstem.clock.Clock`: real time by default, an emulated
stem's virtual time when it has one. Reply timeouts and the link-down silence stay on
the wall clock even then: they bound how long the host waits for bytes, and bytes
arrive in wall time.

:meth:`Link.interrupt`, callable from any thread, ends every wait in progress and
refuses every later send, wait and request with :class:`BodyStopped`; the packets it is
given (a body's drive stop) are written once, after the last byte anybody else sent.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from types import TracebackType
from typing import Callable, Iterable, TypeVar

import serial

from collective.drivers.brainstem import codec
from collective.drivers.brainstem.clock import REAL_TIME, Clock
from collective.drivers.brainstem.codec import Decoder, Garbage, Packet, Truncated
from collective.drivers.brainstem.errors import (BadLengthError, BodyStopped, BrainStemError, LinkDownError,
                                                 NotFoundError, PortError, ReplyTimeoutError)

log = logging.getLogger(__name__)
T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class LinkConfig:
    """Addresses and timings of a link. The defaults suit a real 9600-baud stem."""

    router: int = 2
    #: Addresses replies may come from (tightens resynchronisation).
    modules: frozenset[int] = frozenset({2, 4})
    baud: int = 9600
    reply_timeout_s: float = 0.25
    retries: int = 2
    #: A quiet line this long ends whatever packet was half received.
    idle_gap_s: float = 0.02
    #: The resync flush: wait for this much silence, discarding everything.
    flush_quiet_s: float = 0.25
    #: Silence after which the stem is taken for gone.
    link_down_s: float = 3.0
    #: Longest a write may wait for a line that takes no bytes (nobody reads the far end).
    write_timeout_s: float = 1.0


@dataclass
class LinkStats:
    """What went over the link, for figures and for spotting a sick line."""

    sent: int = 0
    received: int = 0
    heartbeats: int = 0
    garbage_bytes: int = 0
    truncated: int = 0
    retries: int = 0
    #: Bytes written to the port.
    bytes_out: int = 0
    #: Bytes read from the port, counted once decoded and acted on (a heartbeat answered),
    #: so that a virtual clock's handshake knows the host is done with them.
    bytes_in: int = 0


@dataclass
class _Inbox:
    items: deque[Packet | Truncated] = field(default_factory=lambda: deque(maxlen=256))
    ready: threading.Condition = field(default_factory=threading.Condition)


class Link:
    """A host-side BrainStem link over an open pyserial port; use it as a context manager."""

    def __init__(self, port: serial.SerialBase, config: LinkConfig | None = None,
                 clock: Clock = REAL_TIME) -> None:
        self.port = port
        self.config = config or LinkConfig()
        #: The robot's time: what ranging waits and drive pulses sleep on.
        self.clock = clock
        self.stats = LinkStats()
        self._decoder = Decoder(self.config.modules)
        self._inbox = _Inbox()
        self._write_lock = threading.Lock()
        self._request_lock = threading.Lock()
        self._stop = threading.Event()
        self._interrupted = threading.Event()
        self._interrupt_lock = threading.Lock()
        self._failure: BaseException | None = None
        self.last_rx = time.monotonic()
        self.port.timeout = self.config.idle_gap_s
        self.port.write_timeout = self.config.write_timeout_s
        self._thread = threading.Thread(target=self._read_loop, name="brainstem-link", daemon=True)
        self._thread.start()

    @classmethod
    def open(cls, url: str, config: LinkConfig | None = None, clock: Clock = REAL_TIME) -> Link:
        """Open ``url`` (a device path or a pyserial URL) at the config's baud rate."""
        from collective.drivers.brainstem.urlhandler import register

        register()
        config = config or LinkConfig()
        try:
            port = serial.serial_for_url(url, baudrate=config.baud, timeout=config.idle_gap_s,
                                         write_timeout=config.write_timeout_s)
        except (serial.SerialException, ValueError) as err:  # no such device; a URL pyserial does not know
            raise PortError(f"cannot open the serial port {url}: {err}") from None
        return cls(port, config, clock)

    def __enter__(self) -> Link:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Stop the reader and close the port."""
        self._stop.set()
        self._thread.join(timeout=1.0 + self.config.idle_gap_s)
        self.port.close()

    # -- the reader thread --------------------------------------------------------------
    def _read_loop(self) -> None:
        try:
            while not self._stop.is_set():
                data = self.port.read(max(1, self.port.in_waiting))
                if data:
                    self.last_rx = time.monotonic()
                    events = self._decoder.feed(data)
                elif self._decoder.pending:
                    events = self._decoder.idle()
                else:
                    continue
                for event in events:
                    self._event(event)
                self.stats.bytes_in += len(data)
        except (OSError, serial.SerialException, LinkDownError) as err:
            if not self._stop.is_set():
                log.error("link reader stopped: %s", err)
                self._failure = err
        finally:
            with self._inbox.ready:
                self._inbox.ready.notify_all()

    def _event(self, event: codec.Event) -> None:
        if isinstance(event, Garbage):
            self.stats.garbage_bytes += len(event.data)
            log.debug("dropped %d bytes of garbage", len(event.data))
            return
        if isinstance(event, Truncated):
            self.stats.truncated += 1
            log.info("a packet was cut short: %s", event.data.hex())
        else:
            self.stats.received += 1
            kind = codec.heartbeat_of(event)
            if kind in (codec.Heartbeat.S2H_UP, codec.Heartbeat.S2H_DOWN) and event.address == self.config.router:
                self.stats.heartbeats += 1
                self._write(codec.heartbeat_reply(event.address, kind), interruptible=False)
                return
        with self._inbox.ready:
            self._inbox.items.append(event)
            self._inbox.ready.notify_all()

    # -- sending ------------------------------------------------------------------------
    def _write(self, p: Packet, interruptible: bool = True) -> None:
        wire = p.encode()
        with self._write_lock:
            # Checked under the lock: once interrupt() holds it, nothing else goes out after its stop.
            if interruptible:
                self.check_interrupted()
            self._write_locked(wire)

    def _write_locked(self, wire: bytes) -> None:
        try:
            self.port.write(wire)
        except (OSError, serial.SerialException) as err:
            raise LinkDownError(f"the serial port took no bytes: {err}") from err
        self.stats.sent += 1
        self.stats.bytes_out += len(wire)

    def interrupt(self, last: Iterable[Packet] = (), lock_wait_s: float = 0.5) -> None:
        """From any thread: end every wait in progress and refuse every later one with :class:`BodyStopped`.

        The packets ``last`` are written once, on the first call, after whatever another
        thread was writing; if the line stays busy for ``lock_wait_s`` (a write stuck on
        a line that takes no bytes) they are given up, and so is a write that fails.
        """
        with self._interrupt_lock:   # two threads interrupting at once send the last packets once
            if self._interrupted.is_set():
                return
            self._interrupted.set()
        with self._inbox.ready:
            self._inbox.ready.notify_all()
        packets = [p.encode() for p in last]
        if not packets:
            return
        if not self._write_lock.acquire(timeout=lock_wait_s):
            log.warning("the line stayed busy for %.1f s: %d last packets not sent", lock_wait_s, len(packets))
            return
        try:
            for wire in packets:
                self._write_locked(wire)
        except LinkDownError as err:
            log.warning("the last packets were not sent: %s", err)
        finally:
            self._write_lock.release()

    @property
    def interrupted(self) -> bool:
        """Whether :meth:`interrupt` was called."""
        return self._interrupted.is_set()

    def check_interrupted(self) -> None:
        """Raise :class:`BodyStopped` if :meth:`interrupt` was called."""
        if self._interrupted.is_set():
            raise BodyStopped("the body was interrupted")

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass on the robot's clock; :meth:`interrupt` ends it with :class:`BodyStopped`."""
        self.check_interrupted()
        self.clock.sleep(seconds, self._interrupted)

    def send(self, *packets: Packet) -> None:
        """Send packets that expect no reply."""
        self._check_alive()
        for p in packets:
            self._write(p)

    @property
    def alive(self) -> bool:
        """Whether the stem has said anything (a heartbeat will do) within ``link_down_s``."""
        return self._failure is None and time.monotonic() - self.last_rx < self.config.link_down_s

    def _check_alive(self) -> None:
        if self._failure is not None:
            raise LinkDownError(f"the serial port failed: {self._failure}")

    def _take(self, deadline: float) -> Packet | Truncated | None:
        """The next received item, or None at the deadline."""
        with self._inbox.ready:
            while not self._inbox.items:
                self.check_interrupted()
                left = deadline - time.monotonic()
                if left <= 0 or self._failure is not None:
                    return None
                self._inbox.ready.wait(left)
            return self._inbox.items.popleft()

    def _clear(self) -> None:
        with self._inbox.ready:
            self._inbox.items.clear()

    def request(self, packets: Iterable[Packet], parse: Callable[[Packet], T | None], *,
                timeout: float | None = None, retries: int | None = None, noack: bool = True) -> T:
        """Send ``packets`` and return ``parse`` of the first reply it accepts.

        ``parse`` returns None for packets that are not the reply, and raises
        :class:`BadLengthError` for one that is but came back malformed (that attempt
        then counts as failed). With ``noack``, the router's IIC no-ack message means
        :class:`NotFoundError`, raised once the reply that follows it has been taken off
        the line (so it cannot pass for the next request's): resending will not help.
        """
        packets = list(packets)
        timeout = self.config.reply_timeout_s if timeout is None else timeout
        retries = self.config.retries if retries is None else retries
        problem: BrainStemError | None = None
        absent: NotFoundError | None = None
        with self._request_lock:
            for attempt in range(retries + 1):
                if attempt:
                    self.stats.retries += 1
                self._clear()
                self.send(*packets)
                deadline = time.monotonic() + timeout
                while (item := self._take(deadline)) is not None:
                    if isinstance(item, Truncated):
                        problem = BadLengthError(f"a reply was cut short: {item.data.hex()}")
                        continue
                    if noack and item.address == self.config.router and codec.is_no_ack(item):
                        absent = NotFoundError(f"no IIC device acknowledged {packets[0]}")
                        continue
                    try:
                        result = parse(item)
                    except BadLengthError as err:
                        problem = err
                        continue
                    if result is not None:
                        if absent is not None:
                            raise absent   # the reply that follows a no-ack is the bus's 0xFF filler
                        return result
                if absent is not None:
                    raise absent
                self._check_alive()
                if not self.alive:
                    raise LinkDownError(f"the stem has been silent for {time.monotonic() - self.last_rx:.2f} s")
                log.info("no reply to %s (attempt %d)", packets[-1], attempt + 1)
        if problem is not None:
            raise problem
        raise ReplyTimeoutError(f"no reply to {packets[-1]} after {retries + 1} attempts")

    def settle(self, seconds: float, noack_of: Packet | None = None) -> None:
        """Let ``seconds`` pass on the robot (e.g. an SRF08's ranging); a no-ack that arrived meanwhile raises NotFoundError."""
        self.sleep(seconds)
        with self._inbox.ready:
            items = list(self._inbox.items)
            self._inbox.items.clear()
        for item in items:
            if isinstance(item, Packet) and item.address == self.config.router and codec.is_no_ack(item):
                raise NotFoundError(f"no IIC device acknowledged {noack_of or 'a write'}")
        self._check_alive()

    def resync(self) -> None:
        """The resync procedure: flush until the line is quiet, send ``AD 00 AD 00``, expect ``[A] 00 [A] 00``.

        0xAD is the magic address every module answers with its own (README,
        "BrainStem bytes"); ``A`` is the configured router. Raises
        :class:`LinkDownError` if the router does not answer both probes.
        """
        started = time.monotonic()
        limit = started + max(self.config.link_down_s, 4 * self.config.flush_quiet_s)
        # Heartbeats are answered and never queued, so "quiet" means nothing else arrived.
        while time.monotonic() < limit:
            self._clear()
            self.sleep(self.config.flush_quiet_s)
            if not self._inbox.items:
                break
        router = self.config.router
        answered = 0

        def probe_answer(p: Packet) -> bool | None:
            nonlocal answered
            if p == codec.probe_answer(router):
                answered += 1
            return True if answered >= 2 else None

        try:
            self.request([codec.module_probe(), codec.module_probe()], probe_answer, noack=False)
        except ReplyTimeoutError as err:
            raise LinkDownError(f"the router at {router} did not answer the resync: {err}") from err
        log.info("link resynchronised in %.2f s", time.monotonic() - started)
