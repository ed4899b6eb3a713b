"""A process's connection to its team's key space on Zenoh.

Everything received is handed, undecoded, to a sink (an
:class:`~collective.transport.bridge.Inbox`'s push, say) as a :class:`Sample`; decoding and validation happen on the asyncio side, where a
rejection can be counted and reported. Sends are plain puts.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import re
import socket
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

import zenoh

from collective.blackboard import Entry
from collective.transport.codec import ENCODING, encode, encode_entry
from collective.transport.config import ZenohSettings, zenoh_message
from collective.transport.keys import TeamKeys

log = logging.getLogger(__name__)

#: Answers a board query: ``selector -> [(key, payload)]``.
Provider = Callable[[str], list[tuple[str, bytes]]]


class TransportError(RuntimeError):
    """Zenoh could not start or reach the team (a taken port, a bad endpoint or config)."""


#: Zenoh's runtimes are sized from this variable, read once, when a process's first
#: session opens (zenoh-runtime's ZENOH_RUNTIME, e.g. ``(rx: (worker_threads: 4))``).
RUNTIME_ENV = "ZENOH_RUNTIME"


def reserve_rx_workers(peers: int) -> str:
    """Size zenoh's receiving runtime so that links failing together do not silence the rest
    (deploy/GUIDE.md, "Replace a robot").

    Zenoh ends a failed link (a teammate out of range, past its lease) by closing its socket
    with a 10 s SO_LINGER, fixed in zenoh-link-tls and -tcp, on a worker of its RX runtime,
    which has 2 by default. A teammate that drops out leaves data unsent on both links to it
    (each robot connects to the other): both workers waited in ``close`` for up to 10 s, and
    the robot heard nobody meanwhile, not the other teammates' tokens, not its world. A worker
    for each of two links to each of ``peers`` (a robot's teammates, a world's robots), and two
    more, keep it hearing. An operator's own ``ZENOH_RUNTIME`` is kept. Call before the process
    opens its first session; returns the setting in force.
    """
    return os.environ.setdefault(RUNTIME_ENV, f"(rx: (worker_threads: {2 * peers + 2}))")


@contextlib.contextmanager
def open_session(settings: ZenohSettings) -> Iterator[zenoh.Session]:
    """A Zenoh session for ``settings``, closed on every way out.

    Zenoh's own errors become :class:`TransportError` with the first line only: zenoh
    appends Rust source paths and debug dumps a person cannot act on.
    """
    try:
        session = zenoh.open(settings.to_config())
    except zenoh.ZError as err:
        raise start_error(err) from None
    try:
        yield session
    finally:
        session.close()


def start_error(err: zenoh.ZError) -> TransportError:
    """Zenoh's failure to open a session, said in one line a person can act on."""
    said = zenoh_message(str(err))
    if "create a new" in said and "listener" in said:
        bound = re.search(r"bound to [a-z]+/(\[[^\]]+\]|[^\s:/]+):(\d+)", said)
        if bound is not None and _not_ours(bound.group(1).strip("[]"), int(bound.group(2))):
            said += " (that address is not one of this machine's: 0.0.0.0 listens on all of them)"
        else:
            said += " (is that port taken, by another sim, world or router? --listen picks another)"
    return TransportError(f"zenoh could not start (check --listen/--connect and the config): {said}")


def _not_ours(host: str, port: int) -> bool:
    """Whether ``host`` is an address this machine cannot listen on (zenoh's message does
    not say why a listener failed: binding a socket there does)."""
    try:
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as probe:
            probe.bind((host, port))
    except OSError as err:
        return err.errno == errno.EADDRNOTAVAIL
    return False


def sample_kind(sample: zenoh.Sample, liveliness: bool = False) -> str:
    """What a sample says: ``put`` or ``delete``; of a liveliness token, ``alive`` or ``gone``."""
    if sample.kind == zenoh.SampleKind.DELETE:
        return "gone" if liveliness else "delete"
    return "alive" if liveliness else "put"


def fetch_all(session: zenoh.Session, selector: str, timeout: float) -> list[tuple[str, bytes, str]]:
    """Every reply of the queryables for ``selector``, as (key, payload, who answered: its
    attachment, ``""`` if unsaid). No consolidation: each robot's copy of an entry comes
    back, and the receiver's merge keeps the newest (Zenoh's default keeps one per key)."""
    replies = []
    for reply in session.get(selector, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE):
        if reply.ok is not None:
            who = reply.ok.attachment
            replies.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes(),
                            who.to_bytes().decode(errors="replace") if who is not None else ""))
    return replies


@dataclass(frozen=True)
class Sample:
    """One thing heard on the key space. ``kind`` is ``put``, ``delete``, ``alive``, ``gone``."""

    key: str
    payload: bytes
    kind: str
    #: Wall-clock seconds of the sample's Zenoh timestamp, when asked for and present: a
    #: router stamps what it receives (in Zenoh, before any Python runs), so a busy
    #: process still learns when a message really arrived.
    stamp: float | None = None


def held_elsewhere(session: zenoh.Session, token: str, patience: float) -> bool:
    """Whether another session holds the liveliness ``token`` (asked before this process
    declares it), still after ``patience`` seconds: a killed process's token lapses with
    its lease, so a quick restart must not take it for a twin."""
    deadline = time.monotonic() + patience
    while True:
        if not any(reply.ok is not None for reply in session.liveliness().get(token, timeout=1.0)):
            return False
        if time.monotonic() >= deadline:
            return True
        time.sleep(0.25)


class TeamLink:
    """Subscriptions, liveliness, the board queryable and puts for one team member."""

    def __init__(self, session: zenoh.Session, keys: TeamKeys, sink: Callable[[Sample], None],
                 robot: str | None = None, provider: Provider | None = None,
                 watch: Iterable[str] = ("bb", "ring", "alive"), stamps: bool = False, direct: bool = False) -> None:
        self.session, self.keys, self.robot = session, keys, robot
        self._sink = sink  # e.g. an Inbox's push: called on Zenoh's threads
        self._stamps = stamps
        self._declared: list[object] = []
        watch = set(watch)
        # With ``direct`` the sink is called on the Zenoh thread that received the sample
        # (a sink that only appends to a queue, like a robot's): by default zenoh-python
        # hands each sample to a Python thread of its own first, one more thread to be
        # woken (and, on a busy machine, to wait for a processor) before a token reaches
        # its holder. A process whose interpreter is busy (the world) keeps the default,
        # so that Zenoh's threads never wait for it.
        on_sample = zenoh.handlers.Callback(self._on_sample, indirect=not direct)
        if "bb" in watch:
            self._declared.append(session.declare_subscriber(keys.board(), on_sample))
        if "ring" in watch:
            self._declared.append(session.declare_subscriber(keys.ring(), on_sample))
        if "alive" in watch:
            self._declared.append(session.liveliness().declare_subscriber(
                keys.alive(), zenoh.handlers.Callback(self._on_liveliness, indirect=not direct), history=True))
        if provider is not None:
            self._provider = provider
            self._declared.append(session.declare_queryable(keys.board(), self._on_query))
        self._token = None
        self.join()

    def __enter__(self) -> TeamLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def join(self) -> None:
        """Declare this member's liveliness token (again, after :meth:`leave`)."""
        if self.robot is not None and self._token is None:
            self._token = self.session.liveliness().declare_token(self.keys.alive(self.robot))

    def leave(self) -> None:
        """Drop this member's liveliness token: the team treats it as gone (it still answers queries)."""
        if self._token is not None:
            self._token.undeclare()
            self._token = None

    # -- from Zenoh's threads -------------------------------------------------------------
    def _on_sample(self, sample: zenoh.Sample) -> None:
        stamp = sample.timestamp.get_time().timestamp() if self._stamps and sample.timestamp is not None else None
        self._sink(Sample(str(sample.key_expr), sample.payload.to_bytes(), sample_kind(sample), stamp))

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        self._sink(Sample(str(sample.key_expr), b"", sample_kind(sample, liveliness=True)))

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            # The attachment says who answered: a copy of r2's entry held by r1 is r1's word.
            for key, payload in self._provider(str(query.selector.key_expr)):
                query.reply(key, payload, encoding=ENCODING, attachment=self.robot or "")
        except Exception:  # a failing answer must not take Zenoh's thread down
            log.exception("answering %s failed", query.selector)

    # -- sends ----------------------------------------------------------------------------
    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload, encoding=ENCODING)

    def publish(self, entries: Iterable[Entry]) -> int:
        """Put entries on their keys; returns the payload bytes sent."""
        sent = 0
        for e in entries:
            payload = encode_entry(e)
            sent += len(payload)
            self.put(self.keys.entry(e.owner, e.path), payload)
        return sent

    def log(self, message: str, level: int = logging.WARNING, **detail: object) -> None:
        """Report an event on this robot's ``log`` key (and the process log, at ``level``)."""
        log.log(level, "%s: %s", self.robot or "observer", message)
        if self.robot is not None:
            self.put(self.keys.log(self.robot), encode({"msg": message, **detail}))

    def fetch(self, selector: str, timeout: float = 1.0) -> list[tuple[str, bytes]]:
        """Everything the team's queryables answer for ``selector`` (blocking; see :func:`fetch_all`)."""
        return [(key, payload) for key, payload, _ in self.fetch_from(selector, timeout)]

    def fetch_from(self, selector: str, timeout: float = 1.0) -> list[tuple[str, bytes, str]]:
        """Like :meth:`fetch`, with who answered each reply (its attachment; ``""`` if unsaid)."""
        return fetch_all(self.session, selector, timeout)

    def close(self) -> None:
        """Undeclare everything (the session itself is closed by its owner)."""
        self.leave()
        for declared in reversed(self._declared):
            try:
                declared.undeclare()  # type: ignore[attr-defined]
            except Exception:  # already gone with a closing session
                pass
        self._declared.clear()
