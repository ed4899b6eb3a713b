"""``brainstem://WORLD?...``: an emulated robot inside pyserial, no pty needed.

``serial.serial_for_url("brainstem://tabletop?robot=2&noise=realistic")`` (after
:func:`register`) returns a port whose far end is an :class:`EmulatedStem` for robot
``robot`` (1-based) of the world, the other robots standing at their starts. Query keys:

``robot`` (1), ``noise`` (none | realistic, default none), ``seed`` (1), ``scale`` (time
scale, 1), ``baud`` (9600, 0 = unpaced), ``heartbeat`` (seconds, 1.0, 0 = none),
``ranging`` (seconds, 0.065), and faults: ``noack=E6,C0`` (hex IIC addresses),
``garble=N``, ``truncate=N``, ``drop_hb=N``, ``zero=E6:N``, ``dead=1``, ``mute_after=N``
(silent after N commands).

The stem runs on the caller's threads: every read and write first brings it up to the
present, and a read sleeps only until the stem's next event or the read timeout.
"""

from __future__ import annotations

import random
import threading
import time
from urllib.parse import parse_qs, urlparse

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from collective.drivers.brainstem.emulator import EmulatedStem, EmulatorConfig, Faults, world_physics
from collective.sim.models import NOISE
from collective.sim.world import WorldError, load_world

SCHEME = "brainstem"
_PACKAGE = "collective.drivers.brainstem"


def register() -> None:
    """Make ``brainstem://`` known to ``serial.serial_for_url`` (idempotent)."""
    if _PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(_PACKAGE)


def _hex_set(text: str) -> set[int]:
    return {int(part, 16) for part in text.split(",") if part}


def stem_from_url(url: str, now: float) -> EmulatedStem:
    """Build the stem a ``brainstem://`` URL describes; a bad URL raises SerialException."""
    parts = urlparse(url)
    if parts.scheme != SCHEME:
        raise SerialException(f"expected a {SCHEME}:// URL, not {url!r}")
    query = {k: v[-1] for k, v in parse_qs(parts.query).items()}
    try:
        world = load_world(parts.netloc or parts.path.lstrip("/") or "tabletop")
        robot = int(query.pop("robot", "1"))
        noise = NOISE[query.pop("noise", "none")]
        seed = int(query.pop("seed", "1"))
        baud = int(query.pop("baud", "9600"))
        heartbeat = float(query.pop("heartbeat", "1.0"))
        config = EmulatorConfig(baud=baud or None, heartbeat_s=heartbeat or None,
                                ranging_s=float(query.pop("ranging", "0.065")),
                                time_scale=float(query.pop("scale", "1")))
        faults = Faults(no_ack=_hex_set(query.pop("noack", "")), garble=int(query.pop("garble", "0")),
                        truncate=int(query.pop("truncate", "0")), drop_heartbeats=int(query.pop("drop_hb", "0")),
                        dead=query.pop("dead", "0") not in ("0", ""))
        if "mute_after" in query:
            faults.mute_after = int(query.pop("mute_after"))
        for item in filter(None, query.pop("zero", "").split(",")):
            address, _, count = item.partition(":")
            faults.sonar_zero[int(address, 16)] = int(count or "1")
    except (KeyError, ValueError, WorldError) as err:
        raise SerialException(f"bad {SCHEME} URL {url!r}: {err}") from err
    if query:
        raise SerialException(f"unknown {SCHEME} URL options: {', '.join(sorted(query))}")
    physics = world_physics(world, max(robot, len(world.starts)), seed)
    if not 1 <= robot <= len(physics.cells):
        raise SerialException(f"{world.name} has no robot {robot}")
    return EmulatedStem(physics, robot - 1, noise, random.Random(f"{seed}/brainstem/r{robot}"),
                        config, faults, now)


class Serial(SerialBase):
    """A pyserial port whose far end is an emulated BrainStem."""

    stem: EmulatedStem

    def open(self) -> None:
        if self._port is None:
            raise SerialException("a port URL must be given")
        if self.is_open:
            raise SerialException("port already open")
        self._lock = threading.Lock()
        self._rx = bytearray()
        self.stem = stem_from_url(self._port, time.monotonic())
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def _reconfigure_port(self) -> None:
        """Line settings mean nothing to the emulator; its own baud is in the URL."""

    def from_url(self, url: str) -> str:
        return url

    def _pump(self) -> None:
        with self._lock:
            self._rx += self.stem.poll(time.monotonic())

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        self._pump()
        return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise PortNotOpenError()
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        while True:
            self._pump()
            with self._lock:
                if len(self._rx) >= size or (deadline is not None and time.monotonic() >= deadline):
                    out = bytes(self._rx[:size])
                    del self._rx[:size]
                    return out
                wake = self.stem.next_deadline()
            now = time.monotonic()
            limit = deadline if deadline is not None else now + 0.05
            time.sleep(max(0.0, min(wake, limit, now + 0.05) - now))

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        with self._lock:
            now = time.monotonic()
            self._rx += self.stem.poll(now)
            self.stem.receive(bytes(data), now)
        return len(data)

    def reset_input_buffer(self) -> None:
        self._pump()
        with self._lock:
            self._rx.clear()

    def reset_output_buffer(self) -> None:
        """Nothing waits to be sent: writes reach the stem at once."""
