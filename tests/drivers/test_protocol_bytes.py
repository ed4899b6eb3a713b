"""The probe and system values byte for byte, over a real pty, as the modules speak them.

Every byte here is written from the protocol's description (README, "BrainStem bytes"),
as hex literals, never built with the project's codec: a packet is
``[address][length][data...]``, the magic address 0xAD probes (``AD 00`` is answered
``[router] 00``), and cmdVAL_GET ``[m] 02 11 id`` is answered by cmdVAL
``[m] n+2 82 id value...``.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

from collective.drivers.brainstem.devices import module_value, probe
from collective.drivers.brainstem.emulator import EmulatorConfig, team_stems, world_physics
from collective.drivers.brainstem.errors import LinkDownError
from collective.drivers.brainstem.link import Link, LinkConfig
from collective.drivers.brainstem.ptyserver import PtyServer
from collective.sim.models import NOISE
from collective.sim.world import load_world

#: Every wait on the line ends by this wall-clock bound, answer or not.
WAIT_S = 2.0
#: How long a line must stay quiet before we are sure nothing more is coming.
QUIET_S = 0.3


@contextmanager
def raw_port(path: str) -> Iterator[int]:
    """The pty at ``path`` opened raw, as a file descriptor (no pyserial, no codec)."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    try:
        tty.setraw(fd)
        yield fd
    finally:
        os.close(fd)


def read_bytes(fd: int, count: int | None = None, within: float = WAIT_S) -> bytes:
    """What arrives on ``fd``: ``count`` bytes (or until the line has been quiet ``QUIET_S``)."""
    got = bytearray()
    deadline = time.monotonic() + within
    while (count is None or len(got) < count) and time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], QUIET_S if count is None else 0.05)
        if ready:
            got += os.read(fd, 64)
        elif count is None:
            break
    return bytes(got)


@pytest.fixture
def emulated_stem_path() -> Iterator[str]:
    """An emulated tabletop robot on a pty, heartbeats off so that only answers come back."""
    physics = world_physics(load_world("tabletop"))
    stems = team_stems(physics, NOISE["none"], 1, EmulatorConfig(heartbeat_s=None), time.monotonic())
    with PtyServer(stems[:1]) as server:
        yield server.paths[0]


@pytest.mark.parametrize("ask, answer", [
    ("AD 00", "02 00"),                         # the module probe: the router answers with its address
    ("AD 00 AD 00", "02 00 02 00"),             # the resync: two probes, two answers
    ("02 02 11 01", "02 03 82 01 02"),          # cmdVAL_GET router address -> cmdVAL, one value byte
    ("02 02 11 00", "02 03 82 00 02"),          # the GP's own module address
    ("04 02 11 00", "04 03 82 00 04"),          # the Moto's, through the same serial line
])
def test_the_emulator_answers_raw_bytes_as_the_modules_do(emulated_stem_path: str, ask: str, answer: str) -> None:
    with raw_port(emulated_stem_path) as fd:
        os.write(fd, bytes.fromhex(ask))
        assert read_bytes(fd) == bytes.fromhex(answer)


def test_a_firmware_query_is_answered_with_two_value_bytes(emulated_stem_path: str) -> None:
    with raw_port(emulated_stem_path) as fd:
        os.write(fd, bytes.fromhex("02 02 11 08"))
        reply = read_bytes(fd)
    assert reply[:4] == bytes.fromhex("02 04 82 08") and len(reply) == 6


@pytest.mark.parametrize("ask", ["02 00", "02 00 02 00", "04 00"])
def test_a_zero_length_packet_to_a_module_is_not_a_probe(emulated_stem_path: str, ask: str) -> None:
    with raw_port(emulated_stem_path) as fd:
        os.write(fd, bytes.fromhex(ask))
        assert read_bytes(fd) == b""
        os.write(fd, bytes.fromhex("AD 00"))   # and the line is still in step afterwards
        assert read_bytes(fd) == bytes.fromhex("02 00")


class MagicOnlyStem:
    """A stem reduced to a table of answers, on a pty of its own.

    By default it answers ``AD 00`` and the firmware query and nothing else at all (no
    heartbeats, no ``[02] 00``), so a host that finds it must speak the probe the way
    the protocol says.
    """

    ANSWERS = {bytes.fromhex("AD 00"): bytes.fromhex("02 00"),
               bytes.fromhex("02 02 11 08"): bytes.fromhex("02 04 82 08 01 07")}

    def __init__(self, answers: dict[bytes, bytes] | None = None) -> None:
        self.answers = self.ANSWERS if answers is None else answers
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        #: Every packet heard, in order.
        self.packets: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="magic-only-stem", daemon=True)

    def _serve(self) -> None:
        pending = bytearray()
        deadline = time.monotonic() + 60.0   # bounded even if the test forgets to stop it
        while not self._stop.is_set() and time.monotonic() < deadline:
            ready, _, _ = select.select([self._master], [], [], 0.02)
            if not ready:
                continue
            pending += os.read(self._master, 64)
            # [address][length][data...]: cut whole packets off the front.
            while len(pending) >= 2 and len(pending) >= 2 + pending[1]:
                packet, pending = bytes(pending[:2 + pending[1]]), pending[2 + pending[1]:]
                self.packets.append(packet)
                if packet in self.answers:
                    os.write(self._master, self.answers[packet])

    def __enter__(self) -> MagicOnlyStem:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        os.close(self._master)
        os.close(self._slave)


def _config() -> LinkConfig:
    return LinkConfig(flush_quiet_s=0.02, reply_timeout_s=0.25)


def test_the_link_finds_a_stem_that_answers_only_the_magic_address() -> None:
    with MagicOnlyStem() as stem, Link.open(stem.path, _config()) as link:
        link.resync()
        assert stem.packets == [bytes.fromhex("AD 00")] * 2
        assert module_value(link, 2, 8, 2) == bytes.fromhex("01 07")
        found = probe(link, modules=(2,), srf08s=(), compasses=())
    assert [(f.kind, f.address, f.detail) for f in found] == [("module", 2, "firmware 1.7")]


def test_a_stem_that_never_answers_the_probe_is_a_clear_link_down() -> None:
    with MagicOnlyStem(answers={}) as stem, Link.open(stem.path, _config()) as link:
        with pytest.raises(LinkDownError, match="did not answer the resync"):
            link.resync()
    assert stem.packets == [bytes.fromhex("AD 00")] * 2 * (_config().retries + 1)
