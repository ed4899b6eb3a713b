"""``collective foxglove``: a live team in the Foxglove app, through the SDK's WebSocket server.

It watches the team as ``watch`` does (a read-only Zenoh client that waits for the team
if it starts first, with whatever zenoh config the monitor identity has) and serves the
channels a recording holds (:mod:`collective.foxglove.channels`). A client that
subscribes to a derived topic late gets its last message at once, so a map that is done
building still shows.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import TextIO

import foxglove
from foxglove.websocket import ChannelView, Client, ServerListener

from collective.foxglove.channels import TeamChannels
from collective.foxglove.sink import ChannelSink
from collective.stopping import Stop
from collective.task import Task
from collective.transport.config import ZenohSettings
from collective.transport.monitoring import joined

#: How often the bridge sends due grids and last messages to newcomers (seconds).
TICK = 0.2


class _Newcomers(ServerListener):
    """The server's listener: the topics clients subscribed to since the last look."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._topics: set[str] = set()

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        with self._lock:
            self._topics.add(channel.topic)

    def take(self) -> set[str]:
        with self._lock:
            topics, self._topics = self._topics, set()
        return topics


def serve(team: str, settings: ZenohSettings, host: str, port: int, stop: Stop, seconds: float | None = None,
          err: TextIO = sys.stderr, task: Task | None = None) -> int:
    """Serve the team on ``ws://host:port`` until interrupted (or ``seconds``); 2 if the
    server cannot start there."""
    deadline = None if seconds is None else time.monotonic() + seconds
    context = foxglove.Context()
    newcomers = _Newcomers()
    try:
        server = foxglove.start_server(name=f"collective team {team}", host=host, port=port, context=context,
                                       server_listener=newcomers)
    except RuntimeError as error:  # the SDK's FoxgloveError, e.g. the port is taken
        err.write(f"collective: error: the Foxglove server could not start on {host}:{port}: "
                  f"{str(error).removeprefix('FoxgloveError: ')}\n")
        return 2
    err.write(f"serving team {team} to Foxglove on ws://{host}:{server.port}; Ctrl-C to stop\n")
    err.flush()
    sink = ChannelSink(context)
    channels = TeamChannels(team, time.time(), task)
    lock = threading.Lock()

    def take(kind: str, key: str, payload: bytes) -> None:
        with lock:
            sink.log_all(channels.take(time.time() - channels.started, kind, key, payload))

    try:
        with joined(settings, team, take, stop.event, err, deadline) as up:
            if up:
                err.write(f"bridging team {team}\n")
                err.flush()
            while up and not stop.wait(TICK) and (deadline is None or time.monotonic() < deadline):
                with lock:
                    sink.log_all(channels.due(time.time() - channels.started))
                    for topic in newcomers.take():
                        if topic in channels.latest:
                            sink.log(channels.latest[topic])
    finally:
        server.stop()
    return 0
