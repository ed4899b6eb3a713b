"""The BrainStem packet codec, sans-I/O: bytes in, packets and events out.

A packet on the serial link is ``[address][length][data...]`` with at most eight data
bytes, no start byte and no checksum; ``data[0]`` is the command. Addresses are even
(modules are 2..254; IIC devices such as the SRF08 at 0xE0 are addressed the same way
and the router forwards such packets as bus writes). 16-bit values are big-endian. The
one odd address is the magic 0xAD, which only a host sends: ``AD 00`` is the module
probe, and the module on the serial line answers ``[its address] 00``.

Because nothing marks where a packet starts, framing rests on two things: a header is
only accepted when its address and length are plausible (anything else is dropped byte
by byte as :class:`Garbage`), and a quiet line ends whatever was half received
(:meth:`Decoder.idle` turns it into :class:`Truncated`). The link uses the second for
the resync procedure (README, "BrainStem bytes"): flush for 250 ms, send two magic
probes, expect the router's two answers.

Command codes are those of Acroname's legacy reference (acroname.com/brainstem/ref/h/
Commands/); its pages for cmdHB, cmdSRV_REL, cmdSRV_LMT, cmdIIC_RD, cmdVAL_GET and cmdVAL
give the packet layouts used here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

from collective.drivers.brainstem.errors import BadLengthError, ParameterError

#: Most data bytes a packet may carry (the BrainStem 1.0 limit).
MAX_DATA = 8


class Cmd(IntEnum):
    """Command codes (``data[0]``) this stack speaks."""

    HB = 0           # heartbeat
    IIC_XMIT = 2     # internal: the router queues an IIC write (never sent by the host)
    DEV_VAL = 4      # reply carrying device data, e.g. from cmdIIC_RD
    VAL_GET = 17     # read a system parameter
    VAL_SET = 18     # set a system parameter
    VAL_SAV = 19     # save system parameters to EEPROM
    SRV_CFG = 31     # servo configuration byte
    SRV_LMT = 32     # servo position-0 and resolution
    SRV_ABS = 33     # absolute servo position (128 stops a drive motor)
    SRV_REL = 34     # relative servo move
    IIC_RD = 37      # IIC master read
    MSG = 0x80       # message from a module (errors)
    VAL = 0x82       # a module's reply to cmdVAL_GET: [id][value...]


class Heartbeat(IntEnum):
    """cmdHB types: the router sends UP/DOWN alternately, the host echoes each plus two."""

    S2H_UP = 0
    S2H_DOWN = 1
    H2S_UP = 2
    H2S_DOWN = 3
    M2R_UP = 4
    M2R_DOWN = 5


#: cmdIIC_RD DEVCODE bit: send the data to the host as a cmdDEV_VAL reply.
IIC_RD_HOST = 0x80
#: The device id a GP or Moto puts first in a cmdDEV_VAL reply to an IIC read.
IIC_DEVICE_ID = 0x34
#: cmdMSG code for an IIC write nobody acknowledged.
MSG_IIC_NOACK = 0x00
#: Most bytes one cmdIIC_RD may ask for.
IIC_RD_MAX = 6
#: The magic address of the resync and module probe: the only odd address, host to module.
MAGIC = 0xAD
#: Every address a module may see at the head of a host's packet.
HOST_TARGETS = frozenset(range(2, 255, 2)) | {MAGIC}


class ValParam(IntEnum):
    """cmdVAL_GET/SET parameter ids (from the cmdVAL_GET reference page)."""

    MODULE_ADDRESS = 0
    ROUTER_ADDRESS = 1
    HEARTBEAT_RATE = 2
    IIC_BAUD = 3
    SERIAL_BAUD = 4
    HEARTBEAT_MODE = 5
    FIRMWARE_VERSION = 8
    BUILD_NUMBER = 9
    BOARD_TYPE = 10


def _check_byte(name: str, value: int, low: int = 0, high: int = 255) -> None:
    if not isinstance(value, int) or not low <= value <= high:
        raise ParameterError(f"{name} must be an integer in {low}..{high}, not {value!r}")


def check_address(address: int) -> None:
    """Reject anything but an even address 2..254 (module or IIC device)."""
    if not isinstance(address, int) or not 2 <= address <= 254 or address % 2:
        raise ParameterError(f"a BrainStem address is even and in 2..254, not {address!r}")


@dataclass(frozen=True, slots=True)
class Packet:
    """One packet: who it is for (or from) and its data bytes, command first."""

    address: int
    data: bytes = b""

    def __post_init__(self) -> None:
        if self.address != MAGIC:
            check_address(self.address)
        if len(self.data) > MAX_DATA:
            raise ParameterError(f"a packet carries at most {MAX_DATA} data bytes, not {len(self.data)}")

    @property
    def command(self) -> int | None:
        """``data[0]``, or None for a zero-length (sync) packet."""
        return self.data[0] if self.data else None

    def encode(self) -> bytes:
        """The bytes on the wire."""
        return bytes((self.address, len(self.data))) + self.data

    def __str__(self) -> str:
        return f"{self.address:02X}:{len(self.data)}:" + " ".join(f"{b:02X}" for b in self.data)


def packet(address: int, *data: int) -> Packet:
    """A packet from integer bytes, each checked."""
    for i, b in enumerate(data):
        _check_byte(f"data byte {i}", b)
    return Packet(address, bytes(data))


# -- events out of the decoder -----------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Garbage:
    """Bytes dropped because no plausible header started there."""

    data: bytes


@dataclass(frozen=True, slots=True)
class Truncated:
    """A packet whose header arrived but whose data stopped short before the line went quiet."""

    data: bytes


Event = Packet | Garbage | Truncated


@dataclass
class Decoder:
    """Turns a byte stream into packets, resynchronising after garbage.

    ``sources`` narrows which addresses a header may carry (a host knows its modules'
    addresses, which makes resynchronisation much quicker); by default any even address
    2..254 is accepted. Feed bytes as they come and call :meth:`idle` when the line has
    been quiet for longer than a packet's inter-byte gap.
    """

    sources: frozenset[int] | None = None
    _buffer: bytearray = field(default_factory=bytearray, repr=False)
    _garbage: bytearray = field(default_factory=bytearray, repr=False)

    def _plausible_address(self, address: int) -> bool:
        if self.sources is None:
            return address % 2 == 0 and 2 <= address <= 254
        return address in self.sources

    def _plausible(self, address: int, length: int) -> bool:
        return length <= MAX_DATA and self._plausible_address(address)

    def feed(self, data: bytes) -> list[Event]:
        """Every event the new bytes complete, in order."""
        self._buffer += data
        events: list[Event] = []
        buf = self._buffer
        while len(buf) >= 2:
            address, length = buf[0], buf[1]
            if not self._plausible(address, length):
                self._garbage.append(buf.pop(0))
                continue
            if len(buf) < 2 + length:
                break
            self._flush_garbage(events)
            events.append(Packet(address, bytes(buf[2:2 + length])))
            del buf[:2 + length]
        if len(buf) == 1 and not self._plausible_address(buf[0]):
            self._garbage.append(buf.pop(0))
        return events

    def _flush_garbage(self, events: list[Event]) -> None:
        if self._garbage:
            events.append(Garbage(bytes(self._garbage)))
            self._garbage.clear()

    def idle(self) -> list[Event]:
        """The line went quiet: report dropped bytes and whatever packet was cut short."""
        events: list[Event] = []
        self._flush_garbage(events)
        if self._buffer:
            events.append(Truncated(bytes(self._buffer)))
            self._buffer.clear()
        return events

    @property
    def pending(self) -> int:
        """Bytes held towards a packet not yet complete."""
        return len(self._buffer)


# -- packet builders ---------------------------------------------------------------------
def be16(high: int, low: int) -> int:
    """A big-endian 16-bit value from its two bytes."""
    return (high << 8) | low


def to_be16(value: int) -> tuple[int, int]:
    """The two big-endian bytes of a 16-bit value."""
    _check_byte("16-bit value", value, 0, 0xFFFF)
    return value >> 8, value & 0xFF


def module_probe() -> Packet:
    """``AD 00``: the module probe (sent twice, the resync); the router answers ``[its address] 00``."""
    return Packet(MAGIC, b"")


def probe_answer(module: int) -> Packet:
    """A module's answer to the probe: ``[its address] 00``."""
    return Packet(module, b"")


def heartbeat_reply(router: int, kind: int) -> Packet:
    """The host's echo of a stem-to-host heartbeat: its type plus two."""
    if kind not in (Heartbeat.S2H_UP, Heartbeat.S2H_DOWN):
        raise ParameterError(f"the host answers heartbeat types 0 and 1, not {kind}")
    return packet(router, Cmd.HB, kind + 2)


def heartbeat_of(p: Packet) -> int | None:
    """The heartbeat type if ``p`` is a cmdHB packet, else None."""
    if p.command == Cmd.HB and len(p.data) in (2, 3):
        return p.data[1]
    return None


def servo_abs(module: int, index: int, position: int) -> Packet:
    """Set servo ``index`` to ``position`` (0..255; 128 stops a drive motor)."""
    _check_byte("servo index", index, 0, 3)
    _check_byte("servo position", position)
    return packet(module, Cmd.SRV_ABS, index, position)


def servo_rel(module: int, index: int, change: int) -> Packet:
    """Move servo ``index`` by ``change`` (-255..255): offset and a direction byte (1 = up)."""
    _check_byte("servo index", index, 0, 3)
    if not isinstance(change, int) or not -255 <= change <= 255:
        raise ParameterError(f"a relative servo move is in -255..255, not {change!r}")
    return packet(module, Cmd.SRV_REL, index, abs(change), 1 if change >= 0 else 0)


def servo_cfg(module: int, index: int, config: int) -> Packet:
    """Set servo ``index``'s configuration byte (enable, invert, disabled state, speed)."""
    _check_byte("servo index", index, 0, 3)
    _check_byte("servo configuration", config)
    return packet(module, Cmd.SRV_CFG, index, config)


def servo_lmt(module: int, index: int, pos0: int, resolution: int) -> Packet:
    """Set servo ``index``'s position 0 (0..70) and resolution (1..70)."""
    _check_byte("servo index", index, 0, 3)
    _check_byte("servo position 0", pos0, 0, 70)
    _check_byte("servo resolution", resolution, 1, 70)
    return packet(module, Cmd.SRV_LMT, index, pos0, resolution)


def servo_query(module: int, command: int, index: int) -> Packet:
    """Ask for servo ``index``'s position, configuration or limits (a reply follows)."""
    if command not in (Cmd.SRV_ABS, Cmd.SRV_CFG, Cmd.SRV_LMT):
        raise ParameterError(f"servo queries are cmdSRV_ABS, _CFG and _LMT, not {command}")
    _check_byte("servo index", index, 0, 3)
    return packet(module, command, index)


def iic_write(device: int, *data: int) -> Packet:
    """Bytes for IIC device ``device``: the router forwards the packet as a bus write."""
    if not data:
        raise ParameterError("an IIC write needs at least a register byte")
    return packet(device, *data)


def iic_read(router: int, device: int, count: int) -> Packet:
    """Ask the router to read ``count`` bytes (1..6) from IIC device ``device`` for the host."""
    check_address(device)
    _check_byte("IIC read count", count, 1, IIC_RD_MAX)
    return packet(router, Cmd.IIC_RD, IIC_RD_HOST, device | 1, count)


def val_get(module: int, param: int) -> Packet:
    """Ask module ``module`` for system parameter ``param``."""
    _check_byte("parameter id", param)
    return packet(module, Cmd.VAL_GET, param)


def val_reply(module: int, param: int, value: bytes) -> Packet:
    """A module's cmdVAL reply to cmdVAL_GET: ``[m] n+2 82 id value...`` (one or two value bytes)."""
    _check_byte("parameter id", param)
    if not 1 <= len(value) <= 2:
        raise ParameterError(f"a cmdVAL reply carries one or two value bytes, not {len(value)}")
    return Packet(module, bytes((Cmd.VAL, param)) + value)


def val_set(module: int, param: int, *value: int) -> Packet:
    """Set system parameter ``param`` of ``module``."""
    _check_byte("parameter id", param)
    return packet(module, Cmd.VAL_SET, param, *value)


# -- reply parsers -----------------------------------------------------------------------
def is_no_ack(p: Packet) -> bool:
    """Whether ``p`` is the router's message that an IIC write went unacknowledged."""
    return len(p.data) >= 2 and p.data[0] == Cmd.MSG and p.data[1] == MSG_IIC_NOACK


def is_dev_val(p: Packet) -> bool:
    """Whether ``p`` is a cmdDEV_VAL reply carrying IIC data."""
    return len(p.data) >= 2 and p.data[0] == Cmd.DEV_VAL and p.data[1] == IIC_DEVICE_ID


def dev_val_data(p: Packet, count: int) -> bytes:
    """The ``count`` device bytes of a cmdDEV_VAL reply; wrong length is a typed error."""
    if not is_dev_val(p):
        raise BadLengthError(f"expected a cmdDEV_VAL reply, got {p}")
    if len(p.data) != count + 2:
        raise BadLengthError(f"an IIC read of {count} bytes came back with {len(p.data) - 2}: {p}")
    return p.data[2:]


def reply_data(p: Packet, command: int, index: int, count: int) -> bytes:
    """The ``count`` value bytes of a query reply ``[cmd][index][value...]``."""
    if p.command != command or len(p.data) < 2 or p.data[1] != index:
        raise BadLengthError(f"expected a reply to command {command} for {index}, got {p}")
    if len(p.data) != count + 2:
        raise BadLengthError(f"a reply to command {command} carried {len(p.data) - 2} value bytes, "
                             f"not {count}: {p}")
    return p.data[2:]
