"""A byte-level emulator of the thesis's BrainStem network, backed by the simulator's world.

One :class:`EmulatedStem` is one robot: a GP 1.0 (the router, address 2, four servo
outputs), a Moto 1.0 (address 4) and, on the IIC bus, four SRF08 sonars (0xE0 right,
0xE2 back, 0xE4 left, 0xE6 front) and a CMPS03 compass (0xC0). It is sans-I/O: bytes
from the host go in with :meth:`EmulatedStem.receive`, the bytes the modules would send
come out of :meth:`EmulatedStem.poll`, both stamped with the caller's clock, so the same
core serves a pty (:mod:`.pty`) and the ``brainstem://`` pyserial URL handler.

What it models, and why:

* The serial line: at ``baud`` every byte takes ten bit times each way, so a host
  measures what a 9600-baud link really costs. ``baud=None`` turns that off.
* Heartbeats: the router sends s2h heartbeats UP and DOWN alternately and expects the
  host's echo (type + 2) before the next; a miss marks the link down and, like the
  link-down reflex a robot would be configured with, stops both drive servos.
* The treads: the thesis drove them through servo outputs 0 (right) and 1 (left) into the
  motor driver, 128 = stop. Each wheel's speed is proportional to its servo's distance
  from 128 (the right motor is mounted mirrored: below 128 drives it forward). The robot
  advances along its cardinal heading at the mean wheel speed and turns at their
  difference over the track width; its sub-cell offset lives in :class:`Physics` and its
  cell snaps when it crosses a cell boundary, its cardinal heading when its yaw passes
  45 degrees, so the rest of the simulator keeps its cell-based view.
* Sensors read the simulated pose through :class:`SimBody`'s models (ranges, misreads,
  light), and the compass reads the continuous yaw with the noise model's error. An
  SRF08 does not answer on the bus while it is ranging (65 ms), and a read of a silent
  device returns 0xFF bytes, as the cmdIIC_RD reference describes.
* The probe and system values as the modules speak them (README, "BrainStem bytes"):
  ``AD 00`` (the magic address) is answered ``[router] 00`` by the router, the module on
  the serial line; a zero-length packet to a module's own address is not a probe and
  gets nothing. cmdVAL_GET ``[m] 02 11 id`` is answered by cmdVAL ``[m] n+2 82 id v...``.
* Faults on demand (:class:`Faults`): devices that do not ack, garbled or truncated
  replies, dropped heartbeats, zero sonar misreads, a dead link, and a stem that falls
  silent after a number of commands.

Time is the caller's clock times ``time_scale``: on the wall clock a scale of 20 runs
the robot, the ranging and the heartbeats twenty times faster than life. On a
:class:`~collective.drivers.brainstem.clock.VirtualClock` the scale stays 1: emulated
time then costs nothing, and the robot's motion depends only on the packets and the
times they carry. Everything happens in time order, one packet at a time (motion is
integrated up to each packet and each heartbeat before it takes effect), so how the
bytes happened to be split into reads never changes the outcome.
Acroname's own values that this emulator has to report but the reference does not
give (firmware version, build) are the emulator's, marked as such.
"""

from __future__ import annotations

import logging
import math
import random
from dataclasses import dataclass, field

from collective.drivers.brainstem.codec import (HOST_TARGETS, IIC_DEVICE_ID, MAGIC, MSG_IIC_NOACK, Cmd, Decoder,
                                                Heartbeat, Packet, ValParam, heartbeat_of, probe_answer,
                                                val_reply)
from collective.heading import Heading, step
from collective.sim.body import Physics, SimBody
from collective.sim.models import NoiseModel
from collective.sim.world import World

log = logging.getLogger(__name__)

#: The thesis's sonar addresses and the sides they face.
SONARS: dict[int, str] = {0xE0: "right", 0xE2: "back", 0xE4: "left", 0xE6: "front"}
COMPASS = 0xC0
#: Emulator-chosen identification (not Acroname's numbers).
EMULATOR_FIRMWARE = (1, 0)
EMULATOR_BUILD = (0, 1)
SRF08_REVISION = 0x0A
CMPS03_REVISION = 0x0E
#: SRF08 ranging commands and their units.
SRF08_UNITS = {0x50: "inch", 0x51: "cm", 0x52: "us"}
#: The SRF08's address-change sequence, written to its command register (Devantech data sheet).
SRF08_ADDRESS_SEQUENCE = (0xA0, 0xAA, 0xA5)
#: Microseconds of echo flight per inch of range (there and back at ~343 m/s).
US_PER_INCH = 148


@dataclass(frozen=True, slots=True)
class Drive:
    """The emulated treads: which servo drives which side and how fast."""

    right_servo: int = 0
    left_servo: int = 1
    #: Wheel speed per servo step away from 128, inches per second.
    inches_per_s_per_step: float = 0.6
    track_inches: float = 8.0
    #: Steps around 128 the motor driver ignores.
    deadband: int = 2
    #: How short a slipping drive command falls, as a fraction of its distance.
    slip_loss: tuple[float, float] = (0.3, 0.7)
    #: How close to the next cell's edge the robot's bumper lets it get.
    bumper_inches: float = 1.0


@dataclass
class EmulatorConfig:
    """Addresses, timings and the treads of one emulated robot."""

    router: int = 2
    moto: int = 4
    sonars: dict[int, str] = field(default_factory=lambda: dict(SONARS))
    compass: int = COMPASS
    baud: int | None = 9600
    heartbeat_s: float | None = 1.0
    ranging_s: float = 0.065
    time_scale: float = 1.0
    drive: Drive = field(default_factory=Drive)
    stop_on_link_down: bool = True
    #: Quiet time after which a half-received packet is dropped.
    idle_gap_s: float = 0.02


@dataclass
class Faults:
    """Faults to inject; counters count down as they fire. Change them at any time."""

    no_ack: set[int] = field(default_factory=set)   # IIC devices that do not answer
    garble: int = 0                                  # next n replies with a wrong length byte
    truncate: int = 0                                # next n replies missing their last byte
    drop_heartbeats: int = 0                         # next n heartbeats never sent
    sonar_zero: dict[int, int] = field(default_factory=dict)  # address -> next n rangings read 0
    dead: bool = False                               # the stem neither hears nor speaks
    #: After this many host commands (heartbeat echoes not counted) the stem says nothing
    #: more, heartbeats included, but still hears and obeys: a stem whose voice is gone.
    mute_after: int | None = None


class _Srf08:
    """An SRF08 on the bus: command register, light and echo registers, ranging time."""

    def __init__(self, address: int, side: str) -> None:
        self.address, self.side = address, side
        self.pointer = 0
        self.light = 0
        self.echo = 0
        self.busy_until = -math.inf
        self._sequence: list[int] = []

    def write(self, stem: EmulatedStem, data: bytes, now: float) -> None:
        self.pointer = data[0]
        for value in data[1:]:
            if self.pointer == 0:
                self._command(stem, value, now)
            self.pointer += 1

    def _command(self, stem: EmulatedStem, value: int, now: float) -> None:
        if len(self._sequence) == 3:
            self._sequence = []
            if 0xE0 <= value <= 0xFE and value % 2 == 0:
                log.info("SRF08 %#x takes the address %#x", self.address, value)
                stem.readdress(self, value)
            return
        if value == SRF08_ADDRESS_SEQUENCE[len(self._sequence)]:
            self._sequence.append(value)
            return
        self._sequence = []
        units = SRF08_UNITS.get(value)
        if units is None:
            log.info("SRF08 %#x ignores command %#x", self.address, value)
            return
        self.echo, self.light = stem.measure(self, units)
        self.busy_until = now + stem.config.ranging_s

    def read(self, count: int) -> bytes:
        out = bytearray()
        for _ in range(count):
            reg = self.pointer
            if reg == 0:
                out.append(SRF08_REVISION)
            elif reg == 1:
                out.append(self.light)
            elif reg == 2:
                out.append(self.echo >> 8)
            elif reg == 3:
                out.append(self.echo & 0xFF)
            else:
                out.append(0)   # later echoes: the cell model has one object per ray
            self.pointer += 1
        return bytes(out)


class _Cmps03:
    """A CMPS03: revision, byte bearing (0-255) and word bearing in tenths of a degree."""

    def __init__(self, address: int) -> None:
        self.address = address
        self.pointer = 0
        self.busy_until = -math.inf

    def write(self, stem: EmulatedStem, data: bytes, now: float) -> None:
        self.pointer = data[0] + max(len(data) - 1, 0)

    def read(self, count: int, bearing: float) -> bytes:
        tenths = int(round(bearing * 10)) % 3600
        registers = {0: CMPS03_REVISION, 1: int(bearing * 256 / 360) % 256,
                     2: tenths >> 8, 3: tenths & 0xFF}
        out = bytes(registers.get(self.pointer + i, 0) for i in range(count))
        self.pointer += count
        return out


@dataclass
class _Servo:
    position: int = 128
    config: int = 0x80      # enabled, not inverted, speed 0 (moves at once)
    pos0: int = 0
    resolution: int = 70


class EmulatedStem:
    """One robot's BrainStem network, answering host bytes from the simulated world."""

    def __init__(self, physics: Physics, index: int, noise: NoiseModel, rng: random.Random,
                 config: EmulatorConfig | None = None, faults: Faults | None = None, now: float = 0.0) -> None:
        self.physics, self.index, self.noise, self.rng = physics, index, noise, rng
        self.config = config or EmulatorConfig()
        self.faults = faults or Faults()
        self._senses = SimBody(physics, index, noise, rng)
        self._devices: dict[int, _Srf08 | _Cmps03] = {a: _Srf08(a, s) for a, s in self.config.sonars.items()}
        self._devices[self.config.compass] = _Cmps03(self.config.compass)
        self.servos = [_Servo() for _ in range(4)]
        self.iic_baud = 0
        self.yaw = physics.headings[index].degrees
        # A module hears every even address (the router forwards IIC ones) and the magic one.
        self._decoder = Decoder(HOST_TARGETS)
        self._byte_s = 10.0 / self.config.baud if self.config.baud else 0.0
        t = self._t(now)
        self._moved_at = t
        self._efficiency = 1.0
        self._rx: list[tuple[float, bytes]] = []
        self._rx_free = t
        self._last_rx = t
        self._tx: list[tuple[float, bytes]] = []
        self._tx_free = t
        self._next_hb = t + self.config.heartbeat_s if self.config.heartbeat_s else math.inf
        self._hb_kind = Heartbeat.S2H_DOWN
        self._hb_awaiting: int | None = None
        self.link_up = True
        self.heartbeats_sent = 0
        self.heartbeats_answered = 0
        #: Bytes that reached the stem's line (heard or not), for a virtual clock's handshake.
        self.bytes_received = 0
        #: Host packets heard, heartbeat echoes not counted (what ``Faults.mute_after`` counts).
        self.commands_heard = 0

    # -- time ---------------------------------------------------------------------------
    def _t(self, now: float) -> float:
        return now * self.config.time_scale

    def next_deadline(self) -> float:
        """The caller's time at which :meth:`poll` next has something to do."""
        t = min([self._next_hb, *(d for d, _ in self._rx), *(d for d, _ in self._tx)])
        if self._decoder.pending:
            t = min(t, self._last_rx + self.config.idle_gap_s)
        return t / self.config.time_scale

    # -- the serial line ----------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> None:
        """Bytes the host wrote at ``now``; they arrive at the line's pace."""
        self.bytes_received += len(data)
        if self.faults.dead or not data:
            return
        t = self._t(now)
        self._rx_free = max(t, self._rx_free) + len(data) * self._byte_s
        self._rx.append((self._rx_free, bytes(data)))

    def poll(self, now: float) -> bytes:
        """Run the network up to ``now``; the bytes whose transmission has finished by then."""
        t = self._t(now)
        while True:
            arrives = self._rx[0][0] if self._rx else math.inf
            if self._next_hb <= min(arrives, t):
                # A heartbeat due before the next packet goes first: a link-down stop it
                # triggers must cut the motion short at its own time, not at the packet's.
                self._advance(self._next_hb)
                self._heartbeat(self._next_hb)
                self._next_hb += self.config.heartbeat_s or math.inf
            elif arrives <= t:
                at, data = self._rx.pop(0)
                self._last_rx = at
                for event in self._decoder.feed(data):
                    if isinstance(event, Packet):
                        if heartbeat_of(event) is None:
                            self.commands_heard += 1
                            if self.commands_heard - 1 == self.faults.mute_after:
                                log.warning("stem %d falls silent after %d commands", self.index,
                                            self.faults.mute_after)
                        self._advance(at)
                        self._handle(event, at)
                    else:
                        log.info("stem %d dropped %s", self.index, event)
            else:
                break
        if self._decoder.pending and t - self._last_rx > self.config.idle_gap_s:
            for event in self._decoder.idle():
                log.info("stem %d dropped %s", self.index, event)
        self._advance(t)
        out = bytearray()
        while self._tx and self._tx[0][0] <= t:
            out += self._tx.pop(0)[1]
        return bytes(out) if not self.faults.dead else b""

    @property
    def muted(self) -> bool:
        """Whether the stem has fallen silent (``Faults.mute_after``)."""
        after = self.faults.mute_after
        return after is not None and self.commands_heard > after

    def _send(self, p: Packet, t: float, reply: bool = True) -> None:
        if self.faults.dead or self.muted:
            return
        wire = bytearray(p.encode())
        if reply and self.faults.garble > 0 and p.data:
            self.faults.garble -= 1
            wire[1] -= 1
        elif reply and self.faults.truncate > 0 and p.data:
            self.faults.truncate -= 1
            del wire[-1]
        self._tx_free = max(t, self._tx_free) + len(wire) * self._byte_s
        self._tx.append((self._tx_free, bytes(wire)))

    def _heartbeat(self, t: float) -> None:
        if self._hb_awaiting is not None and self.link_up:
            # Before any host has spoken, an unanswered heartbeat is a stem waiting, not a link lost.
            (log.warning if self.commands_heard else log.info)("stem %d: heartbeat unanswered, link down",
                                                               self.index)
            self.link_up = False
            if self.config.stop_on_link_down:
                for idx in (self.config.drive.right_servo, self.config.drive.left_servo):
                    self._set_position(idx, 128)
        self._hb_kind = Heartbeat.S2H_UP if self._hb_kind == Heartbeat.S2H_DOWN else Heartbeat.S2H_DOWN
        if self.muted:
            return   # a silent stem expects no echo of what it did not say
        if self.faults.drop_heartbeats > 0:
            self.faults.drop_heartbeats -= 1
            return
        self._hb_awaiting = self._hb_kind
        self.heartbeats_sent += 1
        self._send(Packet(self.config.router, bytes((Cmd.HB, self._hb_kind))), t, reply=False)

    # -- the modules --------------------------------------------------------------------
    def _handle(self, p: Packet, t: float) -> None:
        cfg = self.config
        if p.address == MAGIC:
            # Only the router is on the host's serial line, so only its answer comes back.
            if p.data:
                log.info("stem %d ignores %s", self.index, p)
            else:
                self._send(probe_answer(cfg.router), t)
        elif p.address == cfg.router:
            self._gp(p, t)
        elif p.address == cfg.moto:
            self._moto(p, t)
        else:
            self._iic_write(p, t)

    def _gp(self, p: Packet, t: float) -> None:
        router, d = self.config.router, p.data
        if not d:
            log.info("GP ignores a zero-length packet (the probe goes to 0x%02X)", MAGIC)
            return
        cmd = d[0]
        kind = heartbeat_of(p)
        if kind is not None:
            if self._hb_awaiting is not None and kind == self._hb_awaiting + 2:
                self._hb_awaiting = None
                self.heartbeats_answered += 1
                if not self.link_up:
                    log.info("stem %d: link up again", self.index)
                self.link_up = True
            return
        if cmd == Cmd.VAL_GET and len(d) == 2:
            value = self._value(d[1], router)
            if value is not None:
                self._send(val_reply(router, d[1], value), t)
        elif cmd == Cmd.VAL_SET and len(d) >= 3:
            if d[1] == ValParam.IIC_BAUD:
                self.iic_baud = d[2]
        elif cmd in (Cmd.SRV_ABS, Cmd.SRV_CFG, Cmd.SRV_LMT, Cmd.SRV_REL) and len(d) >= 2:
            self._servo(p, t)
        elif cmd == Cmd.IIC_RD and len(d) == 4:
            self._iic_read(d, t)
        else:
            log.info("GP ignores %s", p)

    def _value(self, param: int, module: int) -> bytes | None:
        values = {ValParam.MODULE_ADDRESS: bytes((module,)),
                  ValParam.ROUTER_ADDRESS: bytes((self.config.router,)),
                  ValParam.IIC_BAUD: bytes((self.iic_baud,)),
                  ValParam.FIRMWARE_VERSION: bytes(EMULATOR_FIRMWARE),
                  ValParam.BUILD_NUMBER: bytes(EMULATOR_BUILD)}
        return values.get(param)

    def _moto(self, p: Packet, t: float) -> None:
        # The Moto answers system queries; its PWM commands are not emulated (their codes
        # are not in the reference pages we can cite), and the thesis drove the treads
        # through the GP's servo outputs anyway.
        d = p.data
        if len(d) == 2 and d[0] == Cmd.VAL_GET:
            value = self._value(d[1], self.config.moto)
            if value is not None:
                self._send(val_reply(self.config.moto, d[1], value), t)
        else:
            log.info("Moto ignores %s", p)

    def _servo(self, p: Packet, t: float) -> None:
        cmd, idx, args = p.data[0], p.data[1], p.data[2:]
        if idx > 3:
            log.info("GP: servo %d is out of range", idx)
            return
        s = self.servos[idx]
        if cmd == Cmd.SRV_ABS:
            if args:
                self._set_position(idx, args[0])
            else:
                self._send(Packet(self.config.router, bytes((cmd, idx, s.position))), t)
        elif cmd == Cmd.SRV_REL and len(args) == 2:
            self._set_position(idx, max(0, min(255, s.position + (args[0] if args[1] else -args[0]))))
        elif cmd == Cmd.SRV_CFG:
            if args:
                s.config = args[0]
            else:
                self._send(Packet(self.config.router, bytes((cmd, idx, s.config))), t)
        elif cmd == Cmd.SRV_LMT:
            if len(args) == 2:
                if args[0] <= 70 and 1 <= args[1] <= 70:
                    s.pos0, s.resolution = args[0], args[1]
            elif not args:
                self._send(Packet(self.config.router, bytes((cmd, idx, s.pos0, s.resolution))), t)

    def _set_position(self, idx: int, position: int) -> None:
        """Move a servo output; a new drive command slips with the noise model's chance, for its whole length."""
        servo = self.servos[idx]
        if position == servo.position:
            return
        servo.position = position
        drive = self.config.drive
        if idx in (drive.right_servo, drive.left_servo):
            # Drawn here, once per change the stem receives, so the random stream follows
            # the packets and not how often the stem happens to be polled.
            slip = self.noise.slip_p and self.rng.random() < self.noise.slip_p
            self._efficiency = 1.0 - self.rng.uniform(*drive.slip_loss) if slip else 1.0

    def _device(self, address: int, t: float) -> _Srf08 | _Cmps03 | None:
        device = self._devices.get(address)
        if device is None or address in self.faults.no_ack or t < device.busy_until:
            return None   # nobody acknowledges (absent, unplugged, or busy ranging)
        return device

    def _iic_write(self, p: Packet, t: float) -> None:
        device = self._device(p.address, t)
        if device is None:
            self._send(Packet(self.config.router, bytes((Cmd.MSG, MSG_IIC_NOACK))), t)
        elif p.data:
            device.write(self, p.data, t)

    def _iic_read(self, d: bytes, t: float) -> None:
        count = d[3]
        if not 1 <= count <= 6 or not d[2] & 1:
            log.info("GP: bad IIC read %s", d.hex())
            return
        device = self._device(d[2] & 0xFE, t)
        if device is None:
            data = b"\xff" * count
        elif isinstance(device, _Cmps03):
            data = device.read(count, self._bearing())
        else:
            data = device.read(count)
        if d[1] & 0x80:
            self._send(Packet(self.config.router, bytes((Cmd.DEV_VAL, IIC_DEVICE_ID)) + data), t)

    def readdress(self, device: _Srf08, address: int) -> None:
        """Move an SRF08 to a new bus address (its address-change sequence completed)."""
        del self._devices[device.address]
        device.address = address
        self._devices[address] = device

    # -- the world ----------------------------------------------------------------------
    def measure(self, device: _Srf08, units: str) -> tuple[int, int]:
        """A ranging by ``device`` now: the first echo in ``units`` and the light reading."""
        inches = self._senses.sonar(device.side)
        zeros = self.faults.sonar_zero.get(device.address, 0)
        if zeros > 0:
            self.faults.sonar_zero[device.address] = zeros - 1
            inches = 0
        value = {"inch": inches, "cm": round(inches * 2.54), "us": inches * US_PER_INCH}[units]
        return min(value, 0xFFFF), self._senses.light(device.side)

    def _bearing(self) -> float:
        sd = self.noise.compass_sd_degrees
        return (self.yaw + (self.rng.gauss(0.0, sd) if sd else 0.0)) % 360.0

    def _wheel(self, servo: int, sign: int) -> float:
        s = self.servos[servo]
        if not s.config & 0x80:
            return 0.0   # a disabled output sends no pulses: the motor driver stops
        position = 255 - s.position if s.config & 0x40 else s.position
        steps = position - 128
        if abs(steps) <= self.config.drive.deadband:
            return 0.0
        return sign * steps * self.config.drive.inches_per_s_per_step

    def _advance(self, t: float) -> None:
        """Move the robot for the time since the last call at its servos' speeds."""
        dt, self._moved_at = t - self._moved_at, max(t, self._moved_at)
        drive = self.config.drive
        if dt <= 0:
            return
        right = self._wheel(drive.right_servo, -1)   # mirrored: below 128 is forward
        left = self._wheel(drive.left_servo, +1)
        if not right and not left:
            return
        along = (right + left) / 2 * self._efficiency * dt
        self.yaw = (self.yaw + math.degrees((left - right) / drive.track_inches * dt) * self._efficiency) % 360.0
        self._move_along(along)
        heading = Heading.from_degrees(self.yaw)
        if heading != self.physics.headings[self.index]:
            self.physics.headings[self.index] = heading
            self.physics.version += 1

    def _move_along(self, inches: float) -> None:
        if not inches:
            return
        p, i = self.physics, self.index
        h = p.headings[i]
        half = p.world.cell_inches / 2
        ox, oy = p.offsets[i]
        ahead = ox * h.dx + oy * h.dy + inches
        for _ in range(4):   # at most a few cells per step, however long the step
            if abs(ahead) <= half:
                break
            way = h if ahead > 0 else h.back()
            target = step(p.cells[i], way)
            if p.world.is_blocked(*target) or p.occupied(target, i):
                ahead = math.copysign(half - self.config.drive.bumper_inches, ahead)
                break
            p.move(i, target)
            ahead -= math.copysign(p.world.cell_inches, ahead)
        ahead = max(-half, min(half, ahead))
        p.offsets[i] = (ahead * h.dx + ox * (1 - abs(h.dx)), ahead * h.dy + oy * (1 - abs(h.dy)))
        p.version += 1


def team_stems(physics: Physics, noise: NoiseModel, seed: int, config: EmulatorConfig | None = None,
               now: float = 0.0) -> list[EmulatedStem]:
    """One stem per robot of ``physics``, each with its own seeded random stream."""
    return [EmulatedStem(physics, i, noise, random.Random(f"{seed}/brainstem/r{i + 1}"),
                         config if config is not None else EmulatorConfig(), Faults(), now)
            for i in range(len(physics.cells))]


def world_physics(world: World, robots: int | None = None, seed: int = 1) -> Physics:
    """Physics with the world's robots at their starts (``robots`` of them, placed if need be)."""
    physics = Physics(world)
    for x, y, heading in world.with_robots(robots or max(len(world.starts), 1), seed):
        physics.add(x, y, heading)
    return physics
