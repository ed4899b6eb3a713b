"""Watching, recording and replaying a team: `collective watch|record|replay|map`.

Each connects (as a Zenoh client, so it joins nobody's mesh) to ``tcp/127.0.0.1:7447`` by
default, where a running ``collective sim`` listens, or where ``--connect`` or a zenoh
config file says; a monitor started before the team waits for it. They only subscribe
(``replay`` only publishes): watching never slows the robots. ``record`` writes MCAP
when its file ends in ``.mcap``; ``map`` and ``replay`` read both kinds.
"""

from __future__ import annotations

import logging
import select
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from collective.observer import TeamObserver
from collective.render import save_png, terminal_size, to_text
from collective.stopping import Stop
from collective.text import count
from collective.transport.config import ZenohSettings

log = logging.getLogger(__name__)
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
#: Without a terminal, ``record`` says how far it is this often (seconds).
PROGRESS_PERIOD = 5.0


def settings_for(connect: list[str] | None, config: str | None) -> ZenohSettings:
    """A client of ``connect`` (default: a local sim), or a zenoh config file as it is."""
    return ZenohSettings(mode="client", connect=connect or [DEFAULT_ENDPOINT], config_file=config)


# -- record ------------------------------------------------------------------------------
def record(team: str, out: Path, settings: ZenohSettings, seconds: float | None, stop: Stop,
           err: TextIO = sys.stderr, task: Any = None) -> int:
    """Record everything under ``collective/<team>/**`` until interrupted (or ``seconds``),
    as MCAP if ``out`` ends in ``.mcap``. Joining late, it starts from what the team holds."""
    from collective.foxglove.mcap_file import McapRecorder
    from collective.recording import Recorder
    from collective.transport.monitoring import joined

    deadline = None if seconds is None else time.monotonic() + seconds
    recorder = McapRecorder(out, team, task=task) if out.suffix.lower() == ".mcap" else Recorder(out, team)
    live = err.isatty()
    try:
        with joined(settings, team, recorder.write, stop.event, err, deadline) as up:
            if up:
                err.write(f"recording team {team} to {out}; Ctrl-C to stop\n")
                last, shown = time.monotonic(), 0
                while not stop.wait(0.5) and (deadline is None or time.monotonic() < deadline):
                    recorder.tick()
                    # On a terminal, one line counting in place; elsewhere a line each period
                    # in which something came.
                    if live:
                        err.write(f"\r{recorder.count} samples")
                    elif time.monotonic() - last >= PROGRESS_PERIOD and recorder.count != shown:
                        last, shown = time.monotonic(), recorder.count
                        err.write(f"{recorder.count} samples\n")
                    err.flush()
    finally:
        recorder.close()
    err.write(f"{chr(10) if live else ''}{recorder.count} samples written to {out}\n")
    return 0


# -- replay ------------------------------------------------------------------------------
def replay(path: Path, settings: ZenohSettings, speed: float, step: bool, stop: Stop,
           stdin: TextIO = sys.stdin, err: TextIO = sys.stderr) -> int:
    """Publish a recording's samples back, at ``speed`` times the original pace or one
    Enter at a time; liveliness changes are not replayed (they were other sessions').
    Interrupted, it says how far it got and returns 128 plus the signal, as ``sim`` does."""
    from collective.foxglove.mcap_file import read_recording
    from collective.transport.link import open_session
    from collective.transport.monitoring import replay_sample, wait_for_peer

    header, records = read_recording(path)
    sent = 0
    with open_session(settings) as session:
        if not wait_for_peer(session, stop.event):
            if stop.is_set():
                return stop.code()
            err.write("collective: error: replay: nobody to replay to (no peer or router reached)\n")
            return 2
        start = time.monotonic()
        first: float | None = None  # the first replayed sample's time: the wait before it is nobody's
        for r in records:
            if stop.is_set():
                break
            if r.kind not in ("put", "delete"):
                continue
            if first is None:
                first = r.t
            if step:
                err.write(f"[{r.t:8.3f}] {r.kind} {r.key} ({len(r.payload)} bytes) — Enter for the next ")
                err.flush()
                line = _next_line(stdin, stop)
                if line is None:
                    break  # a signal came while it waited for Enter
                if not line:
                    err.write("(end of input)\n")
                    break
            elif speed > 0:
                delay = start + (r.t - first) / speed - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
            replay_sample(session, r.kind, r.key, r.payload)
            sent += 1
        stop.wait(0.2)  # let the last puts leave before the session closes
    if stop.is_set():
        err.write(f"interrupted after {count(sent, 'sample')} of team {header.team} from {path}\n")
        return stop.code()
    err.write(f"replayed {count(sent, 'sample')} of team {header.team} from {path}\n")
    return 0


def _next_line(stdin: TextIO, stop: Stop) -> str | None:
    """The next line of ``stdin`` (``""`` at its end), or ``None`` once a signal comes: a
    plain ``readline`` would wait through Ctrl-C, which only sets ``stop``."""
    try:
        fd = stdin.fileno()
    except (AttributeError, OSError, ValueError):  # no descriptor (a test's stream): it cannot block
        return stdin.readline()
    while not stop.is_set():
        if select.select([fd], [], [], 0.2)[0]:
            return stdin.readline()
    return None


# -- map -----------------------------------------------------------------------------------
@dataclass
class Moment:
    """What a recording's team knew at a moment, and when its samples began and ended."""

    observer: TeamObserver
    first: float | None
    last: float | None


def map_of(path: Path, at: float | None, task: Any = None) -> Moment:
    """The team as a recording knew it at ``at`` seconds (default: its end)."""
    from collective.foxglove.mcap_file import read_recording

    header, records = read_recording(path)
    observer = TeamObserver(header.team, task=task)
    first = last = None
    for r in records:
        first = r.t if first is None else first
        last = r.t
        if at is None or r.t <= at:
            observer.take(r.key, r.payload, r.kind)
    return Moment(observer, first, last)


def render_map(path: Path, png: Path | None, at: float | None, out: TextIO = sys.stdout, task: Any = None) -> int:
    """``collective map``: the map a recording knew at ``at`` seconds (its end: ``None``), as text
    on ``out`` and, with ``png``, a picture; says when the moment lies outside the samples."""
    moment = map_of(path, at, task)
    observer = moment.observer
    when = "its end" if at is None else f"{at:g} s"
    picture = observer.picture(f"{path.name} at {when}: {count(len(observer.robots), 'robot')}")
    text = to_text(picture)
    out.write((text if text.strip() else f"no map known at {when}") + "\n")
    # A moment outside the samples draws an empty or a final map: say which, lest it
    # be taken for what the team knew.
    span = f"its samples run from {moment.first:.1f} to {moment.last:.1f} s" if moment.first is not None else ""
    if not span:
        out.write("the recording holds no samples\n")
    elif at is not None and not observer.robots:
        out.write(f"no robot had been heard by {at:g} s: {span}\n")
    elif at is not None and moment.last is not None and at > moment.last:
        out.write(f"drawn as the recording ended: {span}\n")
    if png is not None and not save_png(picture, png, out, sys.stderr):
        return 1
    return 0


# -- watch ---------------------------------------------------------------------------------
def _rejected_hint(observer: TeamObserver) -> str:
    """The latest rejection, and, when the task's schema refused it (no path covers it, or
    its checker said no), that the team may run another task (entries are checked by the
    task watched with)."""
    reasons = observer.intake.reasons
    if not reasons:
        return ""
    latest = reasons[-1]
    # Every refusal of the schema, an undeclared path's too, comes through the observer's board.
    hint = f"; a team running another task than {observer.task.name}? give --task" \
        if latest == observer.schema_refused else ""
    return f" (the latest: {latest}{hint})"


def view_text(observer: TeamObserver, fit: tuple[int, int] | None = None) -> str:
    """One frame of the live view: the map (within ``fit``, columns and lines, if given),
    then a line per robot."""
    if fit is not None:
        fit = (fit[0], fit[1] - 4 - len(observer.robots))  # room for the lines below the map
    lines = [to_text(observer.picture(), fit), ""]
    status = f"token: {observer.holder or '-'}    samples: {observer.samples}    rejected: {observer.rejected}" \
             f"{_rejected_hint(observer)}"
    lines.append(status if fit is None else status[:fit[0]])  # one line, or the frame scrolls
    lines.append(f"{'robot':6} {'alive':5} {'pose':14} {'state':10} {'winner':12} attention")
    for name in sorted(observer.robots):
        v = observer.robots[name]
        pose = f"{v.pose[0]},{v.pose[1]} {v.pose[2].name[0]}" if v.pose else "-"
        ratings = " ".join(f"{b}={r:g}" for b, r in sorted(v.ratings.items()))
        state = "faulted" if v.fault else v.done or "working"
        lines.append(f"{name:6} {'yes' if v.alive else 'no':5} {pose:14} {state:10} "
                     f"{v.winner or '-':12} {ratings}")
    return "\n".join(lines)


def watch(team: str, settings: ZenohSettings, rate: float, seconds: float | None, stop: Stop,
          png: Path | None = None, out: TextIO = sys.stdout, task: Any = None) -> int:
    """Redraw the team's state ``rate`` times a second, in place, until interrupted; with
    ``png``, the picture of the map as it was at the end is written there too. Joining
    late (even after the mission), it starts from what the team holds. Into a file or a
    pipe (not a terminal) it writes the state once, as it was at the end."""
    from collective.transport.monitoring import joined

    observer = TeamObserver(team, task=task)
    lock = threading.Lock()

    def sink(kind: str, key: str, payload: bytes) -> None:
        with lock:
            observer.take(key, payload, kind)

    deadline = None if seconds is None else time.monotonic() + seconds
    with joined(settings, team, sink, stop.event, sys.stderr, deadline) as up:
        live = out.isatty()
        if live and up:
            out.write("\x1b[2J")
        while up and not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            if live:
                with lock:
                    screen = terminal_size(out)
                    frame = view_text(observer, (screen.columns, screen.lines))
                # Home the cursor and overwrite line by line (erasing each line's rest): no
                # clear between frames, so no flicker.
                out.write("\x1b[H" + frame.replace("\n", "\x1b[K\n") + "\x1b[K\n\x1b[J")
                out.flush()
            stop.wait(1.0 / rate)
        if not live:  # the view once, as it was at the end (empty if nothing answered)
            with lock:
                out.write(view_text(observer) + "\n")
        if up and not observer.samples:
            sys.stderr.write(f"heard no sample of team {team!r}: is that the team's name? (collective sim "
                             f"--team NAME; its default is sim)\n")
        if not up:
            if png is not None:
                sys.stderr.write(f"no picture written to {png}: nothing answered\n")
                return 1
            return 0
    if png is not None:
        with lock:
            picture = observer.picture(f"team {team}, live: {count(len(observer.robots), 'robot')}")
        if not save_png(picture, png, out, sys.stderr):
            return 1
    return 0
