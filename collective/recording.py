"""Recordings of a team's key space: an append-only stream of msgpack records.

The file starts with a header map ``{"format": "collective-recording", "version": 1,
"team": T, "started": unix_time}``; every record after it is ``[t, kind, key, payload]``
with ``t`` seconds since the start and ``kind`` one of ``put``, ``delete``, ``alive``,
``gone``. Records are appended and flushed at least once a second, so a crash loses at
most the last second; a file cut in the middle of a record reads up to the cut.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Callable, Iterator

import msgpack

from collective.text import count

log = logging.getLogger(__name__)
FORMAT = "collective-recording"
VERSION = 1
KINDS = ("put", "delete", "alive", "gone")
#: How long written records may sit in the buffer before they are flushed.
FLUSH_EVERY = 1.0


class RecordingError(ValueError):
    """A file is not a recording (or not one this version reads)."""


@dataclass(frozen=True)
class Record:
    """One sample as recorded."""

    t: float
    kind: str
    key: str
    payload: bytes


@dataclass(frozen=True)
class Header:
    """What a recording says of itself: whose team, and when it started (wall clock, seconds)."""

    team: str
    started: float


class Recorder:
    """Appends records to a file; thread-safe enough for Zenoh's callbacks (one lock)."""

    def __init__(self, path: str | Path, team: str, clock: Callable[[], float] = time.time) -> None:
        self.path = Path(path)
        self._clock = clock
        self.started = clock()
        self._file: BinaryIO = open(self.path, "wb")
        self._lock = threading.Lock()
        self._last_flush = time.monotonic()
        self.count = 0
        self._file.write(msgpack.packb({"format": FORMAT, "version": VERSION, "team": team,
                                        "started": self.started}))
        self._file.flush()

    def write(self, kind: str, key: str, payload: bytes) -> None:
        """Append one sample (``kind``: put, delete, alive or gone), stamped with the time since the start."""
        record = msgpack.packb([round(self._clock() - self.started, 6), kind, key, payload], use_bin_type=True)
        with self._lock:
            self._file.write(record)
            self.count += 1
            self._flush_if_due()

    def _flush_if_due(self) -> None:
        """Flush once a second at most (call with the lock held)."""
        if time.monotonic() - self._last_flush >= FLUSH_EVERY:
            self._file.flush()
            self._last_flush = time.monotonic()

    def tick(self) -> None:
        """Flush if a second has passed (call it now and then when samples are rare)."""
        with self._lock:
            self._flush_if_due()

    def close(self) -> None:
        """Close the file (what was written is kept)."""
        with self._lock:
            self._file.close()


def read(path: str | Path) -> tuple[Header, Iterator[Record]]:
    """The header and the records of a recording; warns (once) if the file was cut short.

    Raises :class:`RecordingError` for a file that is not a recording, and
    FileNotFoundError for a missing one.
    """
    path = Path(path)
    f = open(path, "rb")
    unpacker = msgpack.Unpacker(f, raw=False, strict_map_key=False, max_buffer_size=16 * 1024 * 1024)
    try:
        head = next(unpacker)
    except StopIteration:
        f.close()
        if path.stat().st_size:
            raise RecordingError(f"{path}: cut short before its header ended, not a recording") from None
        raise RecordingError(f"{path}: empty, not a recording (a record that never started?)") from None
    except (ValueError, msgpack.UnpackException):
        f.close()
        raise RecordingError(f"{path}: not a collective recording (its first bytes are no recording's header)") \
            from None
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        f.close()
        raise RecordingError(f"{path}: not a collective recording")
    if head.get("version") != VERSION:
        f.close()
        raise RecordingError(f"{path}: recording version {head.get('version')!r}, this reads {VERSION}")
    started = head.get("started", 0.0)
    if not isinstance(started, (int, float)) or isinstance(started, bool) or not math.isfinite(started) \
            or not 0 <= started < 1e11:
        f.close()
        raise RecordingError(f"{path}: its header is damaged (started {started!r})")
    header = Header(str(head.get("team", "")), float(started))

    def records() -> Iterator[Record]:
        n = 0
        try:
            while True:
                try:
                    item = unpacker.unpack()
                except msgpack.OutOfData:
                    if unpacker.tell() < path.stat().st_size:
                        log.warning("%s: cut short in the middle of a record; reading the %d before it",
                                    path, n)
                    return
                except (ValueError, msgpack.UnpackException):
                    log.warning("%s: damaged after %s; stopping there", path, count(n, "record"))
                    return
                if not (isinstance(item, list) and len(item) == 4 and isinstance(item[0], (int, float))
                        and item[1] in KINDS and isinstance(item[2], str) and isinstance(item[3], bytes)):
                    log.warning("%s: record %d is not [t, kind, key, payload]; stopping there", path, n + 1)
                    return
                n += 1
                yield Record(float(item[0]), item[1], item[2], item[3])
        finally:
            f.close()

    return header, records()
