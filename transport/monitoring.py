"""A bystander's Zenoh: join a team that may not be up yet, hear all of it, ask what it holds.

``watch``, ``record``, ``replay`` and the Foxglove bridge join as clients (so they join
nobody's mesh) and never write to the team, except ``replay``.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from typing import Callable, Iterator, TextIO

import zenoh

from collective.transport.codec import ENCODING
from collective.transport.config import ZenohSettings
from collective.transport.keys import TeamKeys
from collective.transport.link import fetch_all, sample_kind, start_error

#: ``sink(kind, key, payload)``: kind is ``put``, ``delete``, ``alive`` or ``gone``.
Sink = Callable[[str, str, bytes], None]


def open_when_reachable(settings: ZenohSettings, stop: threading.Event, err: TextIO,
                        until: float | None = None, retry: float = 0.5) -> zenoh.Session | None:
    """A client session once the team answers. Until then it tries again every ``retry``
    seconds, having said once that it waits and where; ``None`` if ``stop`` is set or the
    monotonic time ``until`` passes first. Monitors may so start before the team."""
    waiting = False
    while not stop.is_set() and (until is None or time.monotonic() < until):
        config = settings.to_config()
        try:
            return zenoh.open(config)
        except zenoh.ZError as error:
            if "Unable to connect" not in str(error):
                raise start_error(error) from None
        if not waiting:
            where = ", ".join(json.loads(config.get_json("connect/endpoints"))) or settings.config_file
            err.write(f"waiting for the team at {where} (nothing answers there yet); Ctrl-C to stop\n")
            err.flush()
            waiting = True
        stop.wait(retry)
    return None


def hear_team(session: zenoh.Session, keys: TeamKeys, sink: Sink) -> list:
    """Every sample of the team and its liveliness changes, as ``sink(kind, key, payload)``;
    returns the declarations (undeclare them, or close the session)."""
    def on_sample(s: zenoh.Sample) -> None:
        sink(sample_kind(s), str(s.key_expr), s.payload.to_bytes())

    def on_alive(s: zenoh.Sample) -> None:
        sink(sample_kind(s, liveliness=True), str(s.key_expr), b"")

    return [session.declare_subscriber(keys.everything(), on_sample),
            session.liveliness().declare_subscriber(keys.alive(), on_alive, history=True)]


def ask_team(session: zenoh.Session, keys: TeamKeys, sink: Sink, timeout: float = 2.0) -> int:
    """What the team's queryables hold now, handed to ``sink`` as puts (a monitor that joins
    late starts from the whole board, not from the next change); returns how many."""
    replies = fetch_all(session, keys.board("*"), timeout)
    for key, payload, _ in replies:
        sink("put", key, payload)
    return len(replies)


def wait_for_peer(session: zenoh.Session, stop: threading.Event, timeout: float = 10.0) -> bool:
    """Whether a router or peer is linked within ``timeout`` (declarations follow the link)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not stop.is_set():
        info = session.info
        if list(info.routers_zid()) or list(info.peers_zid()):
            return not stop.wait(0.3)  # declarations travel after the link: give them a moment
        stop.wait(0.05)
    return False


def replay_sample(session: zenoh.Session, kind: str, key: str, payload: bytes) -> None:
    """Put (or delete) a recorded sample back on the key space."""
    if kind == "put":
        session.put(key, payload, encoding=ENCODING)
    else:
        session.delete(key)


@contextlib.contextmanager
def joined(settings: ZenohSettings, team: str, sink: Sink, stop: threading.Event, err: TextIO,
           until: float | None = None) -> Iterator[bool]:
    """Join the team as a bystander: wait for it, hear every sample, and start from what its
    queryables hold. Yields whether it joined (``False``: stopped or out of time first)."""
    session = open_when_reachable(settings, stop, err, until)
    if session is None:
        yield False
        return
    try:
        keys = TeamKeys(team)
        declared = hear_team(session, keys, sink)
        ask_team(session, keys, sink)
        yield True
        for d in declared:
            d.undeclare()
    finally:
        session.close()
