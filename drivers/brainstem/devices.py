"""Device drivers on a :class:`Link`: SRF08 sonar, CMPS03 compass, GP servo outputs.

IIC devices are reached through the router: a packet addressed to the device is a bus
write (register pointer first), and ``cmdIIC_RD`` on the router reads from the pointer.
Register maps are the parts' data sheets (Devantech SRF08, CMPS03); the packet layouts are
Acroname's cmdIIC_RD / cmdSRV_* / cmdVAL_GET reference pages (README, "BrainStem bytes"). Every driver checks
its parameters first and raises :class:`ParameterError` before anything is sent.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import IntEnum

from collective.drivers.brainstem import codec
from collective.drivers.brainstem.codec import Cmd, Packet
from collective.drivers.brainstem.errors import (BadReplyError, BodyStopped, BrainStemError, NotFoundError,
                                                 ParameterError)
from collective.drivers.brainstem.link import Link

log = logging.getLogger(__name__)


def _read_iic(link: Link, device: int, register: int, count: int) -> bytes:
    """Point ``device`` at ``register`` and read ``count`` bytes (the no-ack comes before the data)."""
    def parse(p: Packet) -> bytes | None:
        return codec.dev_val_data(p, count) if codec.is_dev_val(p) else None

    return link.request([codec.iic_write(device, register),
                         codec.iic_read(link.config.router, device, count)], parse)


class Units(IntEnum):
    """SRF08 ranging commands: the unit of the result."""

    INCH = 0x50
    CM = 0x51
    US = 0x52


@dataclass(frozen=True, slots=True)
class Ranging:
    """One SRF08 ranging: the first echo (0 = nothing in range) and the light sensor."""

    range: int
    light: int
    units: Units


class Srf08:
    """A Devantech SRF08 sonar at ``address`` (0xE0..0xFE, even)."""

    #: How long a ranging takes by default (the data sheet's 65 ms, plus margin).
    RANGING_S = 0.070

    def __init__(self, link: Link, address: int = 0xE0, ranging_s: float = RANGING_S,
                 byte_s: float | None = None) -> None:
        check_srf08_address(address)
        self.link, self.address, self.ranging_s = link, address, ranging_s
        #: Seconds a byte takes on the line (the ping must reach the sonar before it ranges).
        self.byte_s = 10.0 / link.config.baud if byte_s is None else byte_s

    def ping(self, units: Units = Units.INCH) -> None:
        """Start a ranging (no waiting)."""
        self.link.send(codec.iic_write(self.address, 0, Units(units)))

    def collect(self, units: Units = Units.INCH, polls: int = 5) -> Ranging:
        """The result of the last ranging: light and first echo in one read.

        The sonar does not answer on the bus while it ranges, so a no-ack here is retried
        a few times, ``ranging_s / 4`` apart, before it counts as the device being absent.
        """
        for attempt in range(polls):
            try:
                light, high, low = _read_iic(self.link, self.address, 1, 3)
            except NotFoundError:
                if attempt == polls - 1:
                    raise
                self.link.sleep(self.ranging_s / 4)
                continue
            value = codec.be16(high, low)
            if value == 0xFFFF:
                raise NotFoundError(f"SRF08 {self.address:#x} answered only 0xFF (not on the bus)")
            return Ranging(value, light, Units(units))
        raise NotFoundError(f"SRF08 {self.address:#x} never answered")   # unreachable: polls >= 1

    def range(self, units: Units = Units.INCH) -> Ranging:
        """Ping, wait out the ranging, and read the result."""
        self.ping(units)
        self.link.settle(self.ranging_s + 4 * self.byte_s, noack_of=codec.iic_write(self.address, 0, units))
        return self.collect(units)

    def light(self) -> int:
        """The light sensor as of the last ranging (0..255)."""
        return _read_iic(self.link, self.address, 1, 1)[0]

    def revision(self) -> int:
        """The SRF08's software revision (register 0 reads it)."""
        return _read_iic(self.link, self.address, 0, 1)[0]

    def set_address(self, new: int) -> None:
        """Give the sonar a new bus address; only one SRF08 may be on the bus meanwhile."""
        check_srf08_address(new)
        for value in (0xA0, 0xAA, 0xA5, new):
            self.link.send(codec.iic_write(self.address, 0, value))
        self.address = new


def check_srf08_address(address: int) -> None:
    """SRF08s live at the even addresses 0xE0..0xFE."""
    if not isinstance(address, int) or not 0xE0 <= address <= 0xFE or address % 2:
        raise ParameterError(f"an SRF08 address is even and in 0xE0..0xFE, not {address!r}")


class Cmps03:
    """A Devantech CMPS03 compass (at 0xC0 unless told otherwise)."""

    def __init__(self, link: Link, address: int = 0xC0) -> None:
        codec.check_address(address)
        self.link, self.address = link, address

    def bearing(self) -> float:
        """Degrees clockwise from magnetic north, from the word registers 2-3 (tenths)."""
        tenths = codec.be16(*_read_iic(self.link, self.address, 2, 2))
        if tenths > 3599:
            raise BadReplyError(f"CMPS03 {self.address:#x} reported a bearing of {tenths / 10} degrees")
        return tenths / 10.0

    def bearing_byte(self) -> int:
        """The coarse bearing from register 1: 0..255 for a full circle."""
        return _read_iic(self.link, self.address, 1, 1)[0]

    def bearing_from_byte(self) -> float:
        """The coarse bearing in degrees."""
        return self.bearing_byte() * 360.0 / 256.0

    def revision(self) -> int:
        """The compass's software revision (register 0)."""
        return _read_iic(self.link, self.address, 0, 1)[0]


@dataclass(frozen=True, slots=True)
class ServoConfig:
    """A servo output's configuration byte: enable, invert, disabled state and speed (0..15)."""

    enabled: bool = True
    inverted: bool = False
    disabled_high: bool = False
    speed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.speed, int) or not 0 <= self.speed <= 15:
            raise ParameterError(f"a servo speed is in 0..15, not {self.speed!r}")

    def byte(self) -> int:
        """The cmdSRV_CFG byte (bits 7 ENA, 6 INV, 5 DSTA, 3..0 speed)."""
        return (0x80 * self.enabled) | (0x40 * self.inverted) | (0x20 * self.disabled_high) | self.speed

    @classmethod
    def from_byte(cls, value: int) -> ServoConfig:
        return cls(bool(value & 0x80), bool(value & 0x40), bool(value & 0x20), value & 0x0F)


class Servo:
    """One of the GP's four servo outputs (0..3). On a drive motor, 128 stops it."""

    STOP = 128

    def __init__(self, link: Link, index: int, module: int | None = None) -> None:
        if not isinstance(index, int) or not 0 <= index <= 3:
            raise ParameterError(f"a servo output is 0..3, not {index!r}")
        self.link, self.index = link, index
        self.module = link.config.router if module is None else module
        codec.check_address(self.module)

    def _query(self, command: Cmd, count: int) -> bytes:
        def parse(p: Packet) -> bytes | None:
            if p.address != self.module or p.command != command:
                return None
            return codec.reply_data(p, command, self.index, count)

        return self.link.request([codec.servo_query(self.module, command, self.index)], parse)

    def set(self, position: int) -> None:
        """Absolute position 0..255."""
        self.link.send(codec.servo_abs(self.module, self.index, position))

    def position(self) -> int:
        """The output's current position."""
        return self._query(Cmd.SRV_ABS, 1)[0]

    def move_by(self, change: int) -> None:
        """Relative move, -255..255 (the output clamps at 0 and 255)."""
        self.link.send(codec.servo_rel(self.module, self.index, change))

    def config(self) -> ServoConfig:
        """The output's configuration."""
        return ServoConfig.from_byte(self._query(Cmd.SRV_CFG, 1)[0])

    def set_config(self, config: ServoConfig) -> None:
        """Set the configuration (a disabled output can serve as a digital output)."""
        self.link.send(codec.servo_cfg(self.module, self.index, config.byte()))

    def limits(self) -> tuple[int, int]:
        """(position 0 in ~2.5-degree steps 0..70, resolution in ~0.01-degree steps 1..70)."""
        pos0, resolution = self._query(Cmd.SRV_LMT, 2)
        return pos0, resolution

    def set_limits(self, pos0: int, resolution: int) -> None:
        """Set the travel: ``pos0`` 0..70 and ``resolution`` 1..70."""
        self.link.send(codec.servo_lmt(self.module, self.index, pos0, resolution))


# -- probing -----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Found:
    """Something that answered a probe."""

    kind: str       # "module", "srf08", "cmps03"
    address: int
    detail: str


def module_value(link: Link, module: int, param: int, count: int) -> bytes:
    """System parameter ``param`` of ``module``: cmdVAL_GET ``[m] 02 11 id``, answered ``[m] n+2 82 id v...``."""
    def parse(p: Packet) -> bytes | None:
        if p.address != module or p.command != Cmd.VAL:
            return None
        return codec.reply_data(p, Cmd.VAL, param, count)

    return link.request([codec.val_get(module, param)], parse, retries=0, noack=False)


def probe(link: Link, modules: tuple[int, ...] = (2, 4), srf08s: tuple[int, ...] = tuple(range(0xE0, 0x100, 2)),
          compasses: tuple[int, ...] = (0xC0,)) -> list[Found]:
    """Everything that answers: modules by their firmware version, IIC devices by revision."""
    found: list[Found] = []
    for module in modules:
        try:
            major, minor = module_value(link, module, codec.ValParam.FIRMWARE_VERSION, 2)
        except BodyStopped:
            raise
        except BrainStemError as err:
            log.info("no module at %d: %s", module, err)
            continue
        found.append(Found("module", module, f"firmware {major}.{minor}"))
    for kind, addresses in (("srf08", srf08s), ("cmps03", compasses)):
        for address in addresses:
            try:
                rev = _read_iic(link, address, 0, 1)[0]
            except BodyStopped:
                raise
            except BrainStemError as err:
                log.info("no %s at %#x: %s", kind, address, err)
                continue
            if rev != 0xFF:
                found.append(Found(kind, address, f"revision {rev}"))
    return found
