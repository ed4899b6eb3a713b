"""Watching, recording and replaying a team: `collective watch|record|replay|map`.

Each connects (as a Zenoh client, so it joins nobody's mesh) to ``tcp/127.0.0.1:7447`` by
default, where a running ``collective sim`` listens, or where ``--connect`` or a zenoh
config file says; a monitor started before the team waits for it. They only subscribe
(``replay`` only publishes): watching never slows the robots. ``record`` writes MCAP
when its file ends in ``.mcap``; ``map`` and ``replay`` read both kinds.
"""

from __future__ import annotations

import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Callable, TextIO

import zenoh

from collective.foxglove.mcap_file import McapRecorder, read_recording
from collective.observer import TeamObserver
from collective.recording import Recorder
from collective.render import to_png, to_text
from collective.transport.config import ZenohSettings
from collective.transport.keys import TeamKeys

log = logging.getLogger(__name__)
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def settings_for(connect: list[str] | None, config: str | None) -> ZenohSettings:
    """A client of ``connect`` (default: a local sim), or a zenoh config file as it is."""
    return ZenohSettings(mode="client", connect=connect or [DEFAULT_ENDPOINT], config_file=config)


def _stop_on_signals() -> threading.Event:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def open_session(settings: ZenohSettings, stop: threading.Event, err: TextIO = sys.stderr,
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
                raise
        if not waiting:
            where = ", ".join(json.loads(config.get_json("connect/endpoints"))) or settings.config_file
            err.write(f"waiting for the team at {where} (nothing answers there yet); Ctrl-C to stop\n")
            err.flush()
            waiting = True
        stop.wait(retry)
    return None


def _subscribe(session: zenoh.Session, keys: TeamKeys, sink: Callable[[str, str, bytes], None]) -> list:
    """Every sample of the team and its liveliness changes, as ``sink(kind, key, payload)``."""
    def on_sample(s: zenoh.Sample) -> None:
        sink("delete" if s.kind == zenoh.SampleKind.DELETE else "put", str(s.key_expr), s.payload.to_bytes())

    def on_alive(s: zenoh.Sample) -> None:
        sink("gone" if s.kind == zenoh.SampleKind.DELETE else "alive", str(s.key_expr), b"")

    return [session.declare_subscriber(keys.everything(), on_sample),
            session.liveliness().declare_subscriber(keys.alive(), on_alive, history=True)]


# -- record ------------------------------------------------------------------------------
def record(team: str, out: Path, settings: ZenohSettings, seconds: float | None, err: TextIO = sys.stderr) -> int:
    """Record everything under ``collective/<team>/**`` until interrupted (or ``seconds``),
    as MCAP if ``out`` ends in ``.mcap``."""
    stop = _stop_on_signals()
    deadline = None if seconds is None else time.monotonic() + seconds
    recorder = (McapRecorder if out.suffix == ".mcap" else Recorder)(out, team)
    session = None
    try:
        session = open_session(settings, stop, err, deadline)
        if session is not None:  # else stopped before the team came: the file holds no sample
            subs = _subscribe(session, TeamKeys(team), lambda k, key, p: recorder.write(k, key, p))
            err.write(f"recording team {team} to {out}; Ctrl-C to stop\n")
            while not stop.wait(0.5) and (deadline is None or time.monotonic() < deadline):
                recorder.tick()
                err.write(f"\r{recorder.count} samples")
                err.flush()
            for sub in subs:
                sub.undeclare()
    finally:
        if session is not None:
            session.close()
        recorder.close()
    err.write(f"\n{recorder.count} samples written to {out}\n")
    return 0


# -- replay ------------------------------------------------------------------------------
def _wait_for_peer(session: zenoh.Session, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        info = session.info
        if list(info.routers_zid()) or list(info.peers_zid()):
            time.sleep(0.3)  # declarations travel after the link: give them a moment
            return True
        time.sleep(0.05)
    return False


def replay(path: Path, settings: ZenohSettings, speed: float, step: bool,
           stdin: TextIO = sys.stdin, err: TextIO = sys.stderr) -> int:
    """Publish a recording's samples back, at ``speed`` times the original pace or one
    Enter at a time; liveliness changes are not replayed (they were other sessions')."""
    header, records = read_recording(path)
    stop = _stop_on_signals()
    session = zenoh.open(settings.to_config())
    sent = 0
    try:
        if not _wait_for_peer(session):
            err.write("collective: error: replay: nobody to replay to (no peer or router reached)\n")
            return 2
        start = time.monotonic()
        for r in records:
            if stop.is_set():
                break
            if r.kind not in ("put", "delete"):
                continue
            if step:
                err.write(f"[{r.t:8.3f}] {r.kind} {r.key} ({len(r.payload)} bytes) — Enter for the next ")
                err.flush()
                if not stdin.readline():
                    break
            elif speed > 0:
                delay = start + r.t / speed - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
            if r.kind == "put":
                session.put(r.key, r.payload, encoding=zenoh.Encoding("application/msgpack"))
            else:
                session.delete(r.key)
            sent += 1
        time.sleep(0.2)  # let the last puts leave before the session closes
    finally:
        session.close()
    err.write(f"replayed {sent} samples of team {header.team} from {path}\n")
    return 0


# -- map -----------------------------------------------------------------------------------
def map_of(path: Path, at: float | None) -> TeamObserver:
    """The team as a recording knew it at ``at`` seconds (default: its end)."""
    header, records = read_recording(path)
    observer = TeamObserver(header.team)
    for r in records:
        if at is not None and r.t > at:
            break
        observer.take(r.key, r.payload, r.kind)
    return observer


def render_map(path: Path, png: Path | None, at: float | None, out: TextIO = sys.stdout) -> int:
    observer = map_of(path, at)
    when = "its end" if at is None else f"{at:g} s"
    picture = observer.picture(f"{path.name} at {when}: {len(observer.robots)} robots")
    out.write(to_text(picture) + "\n")
    if png is not None:
        out.write(f"map written to {to_png(picture, png)}\n")
    return 0


# -- watch ---------------------------------------------------------------------------------
def view_text(observer: TeamObserver) -> str:
    """One frame of the live view: the map, then a line per robot."""
    lines = [to_text(observer.picture()), ""]
    lines.append(f"token: {observer.holder or '-'}    samples: {observer.samples}    rejected: {observer.rejected}")
    lines.append(f"{'robot':6} {'alive':5} {'pose':14} {'state':10} {'winner':12} attention")
    for name in sorted(observer.robots):
        v = observer.robots[name]
        pose = f"{v.pose[0]},{v.pose[1]} {v.pose[2].name[0]}" if v.pose else "-"
        ratings = " ".join(f"{b}={r:g}" for b, r in sorted(v.ratings.items()))
        state = "faulted" if v.fault else v.done or "working"
        lines.append(f"{name:6} {'yes' if v.alive else 'no':5} {pose:14} {state:10} "
                     f"{v.winner or '-':12} {ratings}")
    return "\n".join(lines)


def watch(team: str, settings: ZenohSettings, rate: float, seconds: float | None, png: Path | None = None,
          out: TextIO = sys.stdout) -> int:
    """Redraw the team's state ``rate`` times a second, in place, until interrupted; with
    ``png``, the picture of the map as it was at the end is written there too."""
    stop = _stop_on_signals()
    observer = TeamObserver(team)
    lock = threading.Lock()

    def sink(kind: str, key: str, payload: bytes) -> None:
        with lock:
            observer.take(key, payload, kind)

    deadline = None if seconds is None else time.monotonic() + seconds
    session = open_session(settings, stop, sys.stderr, deadline)
    if session is None:
        return 0
    try:
        subs = _subscribe(session, TeamKeys(team), sink)
        out.write("\x1b[2J")
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            with lock:
                frame = view_text(observer)
            # Home the cursor and overwrite line by line (erasing each line's rest): no
            # clear between frames, so no flicker.
            out.write("\x1b[H" + frame.replace("\n", "\x1b[K\n") + "\x1b[K\n\x1b[J")
            out.flush()
            stop.wait(1.0 / rate)
        for sub in subs:
            sub.undeclare()
    finally:
        session.close()
    if png is not None:
        with lock:
            picture = observer.picture(f"team {team}, live: {len(observer.robots)} robots")
        out.write(f"map written to {to_png(picture, png)}\n")
    return 0
