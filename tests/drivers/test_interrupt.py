"""A BrainStem body stops at once when told to, from another thread, whatever it is doing.

The robot's process calls :meth:`BrainStemBody.interrupt` on SIGTERM while its control
thread may be anywhere in a cycle. Each test starts a long operation in a thread, reaches
a known point of it on the emulator's side, interrupts it, and checks three things: the
operation raised :class:`BodyStopped` (well before it would have ended by itself), the
emulated stem saw both drives set to the stop position (128), and every later call
raises too without sending anything.

The wall-clock bounds here only keep a broken build from hanging the suite; they are an
order of magnitude above what an interrupt takes and far below what the uninterrupted
operation would.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import pytest

from collective.drivers.brainstem.body import BrainStemBody
from collective.drivers.brainstem.calibration import Calibration
from collective.drivers.brainstem.clock import VirtualClock
from collective.drivers.brainstem.devices import Servo, module_value
from collective.drivers.brainstem.emulator import EmulatedStem
from collective.drivers.brainstem.errors import BodyStopped, ReplyTimeoutError
from collective.drivers.brainstem.link import Link, LinkConfig

#: Longest a test waits for something the emulator should do at once.
SOON_S = 5.0


@dataclass
class Outcome:
    """How an operation run in a thread ended."""

    error: BaseException | None = None
    ended_at: float = math.inf


def in_thread(call: Callable[[], object]) -> tuple[threading.Thread, Outcome]:
    outcome = Outcome()

    def run() -> None:
        try:
            call()
        except BaseException as err:   # noqa: BLE001 - handed to the test to assert on
            outcome.error = err
        finally:
            outcome.ended_at = time.monotonic()

    thread = threading.Thread(target=run, name="body-operation", daemon=True)
    thread.start()
    return thread, outcome


def wait_for(condition: Callable[[], bool], within: float = SOON_S) -> bool:
    deadline = time.monotonic() + within
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.001)
    return condition()


def drives(stem: EmulatedStem) -> list[int]:
    return [s.position for s in stem.servos[:2]]


def assert_every_later_call_is_refused(body: BrainStemBody) -> None:
    sent = body.link.stats.sent
    for call in (lambda: body.sonar("front"), lambda: body.light("front"), body.compass, body.sense,
                 lambda: body.forward("front"), lambda: body.turn(1), body.stop):
        with pytest.raises(BodyStopped):
            call()
    assert body.link.stats.sent == sent


def test_an_interrupt_ends_a_reply_wait_and_stops_the_drives_on_virtual_time(make_rig) -> None:
    # A reply that never comes: the stem falls silent, and the wait would last 3 x 30 s.
    cal = Calibration(reply_timeout_s=30.0)
    rig = make_rig(virtual=True, calibration=cal)
    body = BrainStemBody(rig.link, cal)
    Servo(rig.link, 0).set(118)
    Servo(rig.link, 1).set(138)
    assert Servo(rig.link, 1).position() == 138 and drives(rig.stem) == [118, 138]
    rig.stem.faults.mute_after = heard = rig.stem.commands_heard
    virtual_before = rig.link.clock.now()
    thread, outcome = in_thread(body.compass)
    assert wait_for(lambda: rig.stem.commands_heard > heard)   # the request is out, unanswered
    interrupted_at = time.monotonic()
    body.interrupt()
    thread.join(timeout=SOON_S)
    assert isinstance(outcome.error, BodyStopped)
    assert outcome.ended_at - interrupted_at < SOON_S < cal.reply_timeout_s
    assert wait_for(lambda: drives(rig.stem) == [128, 128]), drives(rig.stem)
    assert rig.link.clock.now() == virtual_before   # no emulated time passed for it
    assert_every_later_call_is_refused(body)


def test_an_interrupt_ends_a_drive_pulse_on_the_wall_clock(make_rig) -> None:
    # A robot believed slow, at the speed of life: its first pulse would last 30 s.
    cal = Calibration(forward_inches_per_s=0.5, max_pulse_s=30.0)
    rig = make_rig(scale=1.0, calibration=cal)
    body = BrainStemBody(rig.link, rig.calibration)
    thread, outcome = in_thread(lambda: body.forward("front"))
    assert wait_for(lambda: drives(rig.stem) != [128, 128])   # the treads are running
    interrupted_at = time.monotonic()
    body.interrupt()
    thread.join(timeout=SOON_S)
    assert isinstance(outcome.error, BodyStopped)
    assert outcome.ended_at - interrupted_at < SOON_S < cal.max_pulse_s
    assert wait_for(lambda: drives(rig.stem) == [128, 128]), drives(rig.stem)
    # The emulator integrates the treads up to the stop packets: the pulse was cut short.
    assert rig.physics.cells[0] == (3, 3) and abs(rig.physics.offsets[0][0]) < 3.0, rig.physics.offsets[0]
    assert_every_later_call_is_refused(body)


def test_an_interrupt_ends_a_sonar_wait_on_the_wall_clock(make_rig) -> None:
    # The SRF08's ranging, slowed to 30 s of waiting: an interrupt must not sit it out.
    cal = Calibration(ranging_s=30.0)
    rig = make_rig(scale=1.0, calibration=cal)
    body = BrainStemBody(rig.link, rig.calibration)
    sent = rig.link.stats.sent
    thread, outcome = in_thread(lambda: body.sonar("front"))
    assert wait_for(lambda: rig.link.stats.sent > sent)   # pinged: now it waits out the ranging
    heard = rig.stem.commands_heard
    interrupted_at = time.monotonic()
    body.interrupt()
    thread.join(timeout=SOON_S)
    assert isinstance(outcome.error, BodyStopped)
    assert outcome.ended_at - interrupted_at < SOON_S < cal.ranging_s
    assert wait_for(lambda: rig.stem.commands_heard >= heard + 2)   # both drive stops
    assert_every_later_call_is_refused(body)


class _NeverCatchesUp:
    """A far end that never reports caught up: an emulator that has wedged."""

    def caught_up(self, now: float) -> bool:
        return False

    def next_event(self) -> float:
        return math.inf

    def wake(self) -> None:
        """Nothing to wake."""


def test_a_virtual_sleep_waiting_for_a_wedged_emulator_ends_when_cancelled() -> None:
    clock = VirtualClock(handshake_s=60.0)
    clock.bind(_NeverCatchesUp())
    cancel = threading.Event()
    thread, outcome = in_thread(lambda: clock.sleep(1.0, cancel))
    time.sleep(0.05)   # let it get into the handshake
    cancelled_at = time.monotonic()
    cancel.set()
    thread.join(timeout=SOON_S)
    assert isinstance(outcome.error, BodyStopped)
    assert outcome.ended_at - cancelled_at < SOON_S
    assert clock.now() == 0.0
    with pytest.raises(BodyStopped):
        clock.sleep(0.5, cancel)


def test_a_second_interrupt_sends_nothing_more(virtual_rig) -> None:
    body = BrainStemBody(virtual_rig.link, virtual_rig.calibration)
    body.interrupt()
    sent = virtual_rig.link.stats.sent
    body.interrupt()
    assert virtual_rig.link.stats.sent == sent and virtual_rig.link.interrupted


def test_brainstem_emulate_falls_silent_after_the_commands_it_was_told() -> None:
    # The command line a robot-process test uses: --mute-after N commands (the resync's two
    # probes count), then nothing more, not even a heartbeat; SIGTERM still ends it cleanly.
    proc = subprocess.Popen([sys.executable, "-m", "collective", "brainstem", "emulate", "--world", "tabletop",
                             "--noise", "none", "--time-scale", "20", "--mute-after", "3"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/"), proc.stderr.read() if proc.poll() is not None else path
        with Link.open(path, LinkConfig(flush_quiet_s=0.02, reply_timeout_s=0.25)) as link:
            link.resync()                                   # commands 1 and 2
            assert module_value(link, 2, 0, 1) == b"\x02"   # command 3: the last one answered
            with pytest.raises(ReplyTimeoutError):
                module_value(link, 2, 0, 1)
            heartbeats = link.stats.heartbeats
            time.sleep(0.2)                                 # four heartbeat periods at 20 times life
            assert link.stats.heartbeats == heartbeats
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=SOON_S) == 0
        said = proc.stderr.read()
        assert 'stands at 3,3 facing west: its TOML needs [start] x = 3, y = 3, heading = "west"' in said
        assert "falls silent after 3 commands" in said
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
