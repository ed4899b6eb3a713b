"""MCAP recordings of a team: ``record --out run.mcap``, ``export``, and reading them back.

A recording holds every sample on its raw channel (schema ``collective.Sample``) beside
the derived channels of :mod:`collective.foxglove.channels`; its metadata record
``collective`` names the team and the Unix time that sample times count from. The file
is written by the Foxglove SDK and read with the ``mcap`` library. Chunks are closed and
flushed every quarter of a second, so a recorder killed mid-run loses at most that, and
the file reads up to the cut: without the summary a finished file ends with, it is read
front to back (README, "Watch in Foxglove").
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import foxglove
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from collective.task import Task
from collective.foxglove.channels import SAMPLE, TeamChannels, sample_from_message
from collective.foxglove.sink import ChannelSink
from collective.recording import FORMAT, VERSION, Header, Record, RecordingError
from collective.recording import read as read_rec

log = logging.getLogger(__name__)
MAGIC = b"\x89MCAP0\r\n"
#: The name of the metadata record that makes an MCAP file a collective recording.
METADATA = "collective"
#: How often chunks are closed and written out (seconds): what a crash may lose.
FLUSH_EVERY = 0.25


class McapRecorder:
    """Records a team to an MCAP file, with :class:`~collective.recording.Recorder`'s
    interface; thread-safe for Zenoh's callbacks (one lock)."""

    def __init__(self, path: str | Path, team: str, clock: Callable[[], float] = time.time,
                 started: float | None = None, task: Task | None = None) -> None:
        self.path = Path(path)
        self._clock = clock
        self.started = clock() if started is None else started
        context = foxglove.Context()
        self._writer = foxglove.open_mcap(self.path, allow_overwrite=True, context=context)
        self._writer.write_metadata(METADATA, {"format": FORMAT, "version": str(VERSION), "team": team,
                                               "started": repr(self.started)})
        self._sink = ChannelSink(context)
        self.channels = TeamChannels(team, self.started, task)
        self._lock = threading.Lock()
        self._last_flush = time.monotonic()
        self._closed = False
        self.count = 0

    def _now(self) -> float:
        return self._clock() - self.started

    def write(self, kind: str, key: str, payload: bytes, t: float | None = None) -> None:
        """One sample, at ``t`` seconds since the start (default: now)."""
        with self._lock:
            if self._closed:
                return  # a Zenoh callback that came after the end
            self._sink.log_all(self.channels.take(self._now() if t is None else t, kind, key, payload))
            self.count += 1
            self._flush_if_due()

    def tick(self) -> None:
        """Send the grids if due and flush if a second has passed (call it when samples are rare)."""
        with self._lock:
            if not self._closed:
                self._sink.log_all(self.channels.due(self._now()))
                self._flush_if_due()

    def _flush_if_due(self) -> None:
        if time.monotonic() - self._last_flush >= FLUSH_EVERY:
            self._writer.flush()  # closes the chunk: what is on disk reads without the rest
            self._last_flush = time.monotonic()

    def close(self, t: float | None = None) -> None:
        """The last grids (as the map was at ``t``, default now), then the file's summary."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._sink.log_all(self.channels.flush(self._now() if t is None else t))
            self._writer.close()


def export(source: Path, out: Path) -> int:
    """Write ``source`` (a ``.rec`` or MCAP recording) as an MCAP recording; returns the
    number of samples."""
    header, records = read_recording(source)
    recorder = McapRecorder(out, header.team, started=header.started)
    last = 0.0
    try:
        for r in records:
            recorder.write(r.kind, r.key, r.payload, r.t)
            last = r.t
    finally:
        recorder.close(last)
    return recorder.count


@dataclass(frozen=True)
class Logged:
    """One message of an MCAP recording, with its channel's topic and schema name."""

    topic: str
    schema: str
    t: float   # seconds since the recording began
    data: bytes


def _records(path: Path) -> Iterator[Any]:
    """The file's MCAP records, up to a cut (with a warning) if it has one."""
    count = 0
    with open(path, "rb") as f:
        reader = StreamReader(f)
        try:
            for record in reader.records:
                count += isinstance(record, Message)
                yield record
        except Exception as err:  # noqa: BLE001 - a cut record fails the parser it lands in
            # (EndOfFile, struct.error, a compressor's error, garbage read as a length):
            # everything before it was whole.
            log.warning("%s: cut short (%s); reading the %d messages before the cut",
                        path, type(err).__name__, count)


def read_logged(path: str | Path) -> tuple[Header, Iterator[Logged]]:
    """The header and every message of an MCAP recording, in the order written.

    Raises :class:`RecordingError` for a file that is not MCAP, or MCAP that is not a
    collective recording, and FileNotFoundError for a missing one.
    """
    path = Path(path)
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise RecordingError(f"{path}: not an MCAP file")
    records = _records(path)
    started_ns = 0.0  # set from the metadata, which comes before any message
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}

    def note(record: Any) -> Logged | None:
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            channels[record.id] = (record.topic, record.schema_id)
        elif isinstance(record, Message) and record.channel_id in channels:
            topic, schema_id = channels[record.channel_id]
            return Logged(topic, schemas.get(schema_id, ""), (record.log_time - started_ns) / 1e9, record.data)
        return None

    header = None
    for record in records:
        note(record)
        if isinstance(record, Metadata) and record.name == METADATA:
            try:
                header = Header(record.metadata["team"], float(record.metadata["started"]))
            except (KeyError, ValueError):
                raise RecordingError(f"{path}: its collective metadata is damaged") from None
            started_ns = header.started * 1e9
            break
        if isinstance(record, Message):
            break
    if header is None:
        raise RecordingError(f"{path}: an MCAP file, but not a collective recording")

    def logged() -> Iterator[Logged]:
        for record in records:
            message = note(record)
            if message is not None:
                yield message

    return header, logged()


def read_mcap(path: str | Path) -> tuple[Header, Iterator[Record]]:
    """The header and the raw samples of an MCAP recording, like :func:`collective.recording.read`."""
    header, logged = read_logged(path)

    def samples() -> Iterator[Record]:
        for m in logged:
            if m.schema != SAMPLE:
                continue
            try:
                yield sample_from_message(json.loads(m.data))
            except ValueError as err:  # json's errors are ValueErrors too
                log.warning("%s: a damaged sample on %s (%s); skipped", path, m.topic, err)

    return header, samples()


def read_recording(path: str | Path) -> tuple[Header, Iterator[Record]]:
    """The samples of a recording, MCAP or ``.rec``, told apart by their first bytes."""
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
    return read_mcap(path) if head == MAGIC else read_rec(path)
