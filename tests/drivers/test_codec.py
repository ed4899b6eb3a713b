"""The packet codec: round trips, the command builders' bytes, and fuzzing the decoder."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from collective.drivers.brainstem import codec
from collective.drivers.brainstem.codec import Cmd, Decoder, Garbage, Packet, Truncated
from collective.drivers.brainstem.errors import BadLengthError, ParameterError

addresses = st.integers(1, 127).map(lambda a: 2 * a)
packets = st.builds(Packet, addresses, st.binary(max_size=codec.MAX_DATA))


def decode_all(data: bytes, chunks: list[int] | None = None, sources: frozenset[int] | None = None,
               ) -> list[codec.Event]:
    decoder = Decoder(sources)
    events: list[codec.Event] = []
    pos = 0
    for size in chunks or []:
        events += decoder.feed(data[pos:pos + size])
        pos += size
    events += decoder.feed(data[pos:])
    return events + decoder.idle()


@given(st.lists(packets, max_size=20), st.lists(st.integers(0, 7), max_size=40))
def test_any_packet_stream_round_trips_whatever_the_chunking(stream: list[Packet], chunks: list[int]) -> None:
    wire = b"".join(p.encode() for p in stream)
    assert decode_all(wire, chunks) == stream


@settings(max_examples=300)
@given(st.binary(max_size=200), st.lists(st.integers(0, 9), max_size=30))
def test_no_input_crashes_the_decoder_and_every_byte_is_accounted_for(data: bytes, chunks: list[int]) -> None:
    events = decode_all(data, chunks)
    total = 0
    for e in events:
        assert isinstance(e, (Packet, Garbage, Truncated))
        total += len(e.encode()) if isinstance(e, Packet) else len(e.data)
        if isinstance(e, Packet):
            assert len(e.data) <= codec.MAX_DATA and e.address % 2 == 0
    assert total == len(data)


@settings(max_examples=300)
@given(st.binary(max_size=64), packets, st.lists(packets, max_size=3))
def test_after_garbage_and_a_quiet_line_the_next_valid_packet_decodes(garbage: bytes, first: Packet,
                                                                        rest: list[Packet]) -> None:
    decoder = Decoder()
    decoder.feed(garbage)
    decoder.idle()   # the link's 250 ms flush
    events = decoder.feed(b"".join(p.encode() for p in [first, *rest]))
    assert [e for e in events if isinstance(e, Packet)] == [first, *rest]


@settings(max_examples=300)
@given(st.binary(max_size=64).filter(lambda b: all(x not in (2, 4) for x in b)), packets)
def test_known_sources_resync_without_waiting_when_garbage_has_no_source_byte(garbage: bytes,
                                                                              p: Packet) -> None:
    p = Packet(2 if p.address % 4 else 4, p.data)
    events = decode_all(garbage + p.encode(), sources=frozenset({2, 4}))
    assert events[-1] == p
    assert all(isinstance(e, Garbage) for e in events[:-1])


def test_a_packet_cut_short_is_reported_truncated_when_the_line_goes_quiet() -> None:
    decoder = Decoder()
    assert decoder.feed(bytes([2, 4, 4, 0x34])) == []
    assert decoder.pending == 4
    assert decoder.idle() == [Truncated(bytes([2, 4, 4, 0x34]))]
    assert decoder.pending == 0


def test_implausible_headers_are_dropped_byte_by_byte() -> None:
    # 0xFF (odd) and a length of 9 cannot start a packet; the heartbeat after them can.
    events = decode_all(bytes([0xFF, 0x02, 0x09]) + bytes([2, 2, 0, 0]))
    assert events == [Garbage(bytes([0xFF, 0x02, 0x09])), Packet(2, bytes([0, 0]))]


def test_builders_produce_the_bytes_of_the_protocol() -> None:
    assert codec.servo_abs(2, 0, 128).encode() == bytes.fromhex("0203210080")
    assert codec.iic_read(2, 0xE0, 2).encode() == bytes.fromhex("02042580E102")
    assert codec.iic_write(0xE0, 0x00, 0x51).encode() == bytes.fromhex("E0020051")
    assert codec.module_probe().encode() + codec.module_probe().encode() == bytes.fromhex("AD00AD00")
    assert codec.probe_answer(2).encode() == bytes.fromhex("0200")
    assert codec.val_reply(2, codec.ValParam.ROUTER_ADDRESS, b"\x02").encode() == bytes.fromhex("0203820102")
    assert codec.heartbeat_reply(2, codec.Heartbeat.S2H_UP).encode() == bytes.fromhex("02020002")
    assert codec.heartbeat_reply(2, codec.Heartbeat.S2H_DOWN).encode() == bytes.fromhex("02020003")
    assert codec.servo_rel(2, 1, -5).encode() == bytes.fromhex("0204220105" "00")
    assert codec.servo_lmt(2, 3, 18, 35).encode() == bytes.fromhex("0204200312" "23")
    assert codec.val_get(4, codec.ValParam.FIRMWARE_VERSION).encode() == bytes.fromhex("04021108")


def test_replies_parse_big_endian_and_reject_wrong_lengths() -> None:
    reply = Packet(2, bytes([Cmd.DEV_VAL, codec.IIC_DEVICE_ID, 0x01, 0x2C]))
    assert codec.dev_val_data(reply, 2) == b"\x01\x2c"
    assert codec.be16(*codec.dev_val_data(reply, 2)) == 300
    assert codec.to_be16(3599) == (0x0E, 0x0F)
    with pytest.raises(BadLengthError):
        codec.dev_val_data(reply, 3)
    with pytest.raises(BadLengthError):
        codec.dev_val_data(Packet(2, bytes([Cmd.SRV_ABS, 0, 128])), 1)
    assert codec.is_no_ack(Packet(2, bytes([0x80, 0x00])))
    assert codec.reply_data(Packet(2, bytes([Cmd.SRV_ABS, 1, 140])), Cmd.SRV_ABS, 1, 1) == b"\x8c"
    with pytest.raises(BadLengthError):
        codec.reply_data(Packet(2, bytes([Cmd.SRV_ABS, 0, 140])), Cmd.SRV_ABS, 1, 1)


@pytest.mark.parametrize("build", [
    lambda: Packet(3, b""), lambda: Packet(0, b""), lambda: Packet(2, bytes(9)),
    lambda: codec.servo_abs(2, 4, 128), lambda: codec.servo_abs(2, 0, 256),
    lambda: codec.servo_rel(2, 0, 300), lambda: codec.servo_lmt(2, 0, 71, 10),
    lambda: codec.servo_lmt(2, 0, 0, 0), lambda: codec.iic_read(2, 0xE0, 7),
    lambda: codec.iic_read(2, 0xE1, 1), lambda: codec.iic_write(0xE0),
    lambda: codec.heartbeat_reply(2, 2), lambda: codec.to_be16(70000),
    lambda: Packet(0xAB, b""), lambda: codec.val_reply(2, 8, b""), lambda: codec.val_reply(2, 8, bytes(3)),
])
def test_bad_parameters_are_rejected_with_a_clear_error(build) -> None:
    with pytest.raises(ParameterError):
        build()


def test_a_module_hears_the_magic_probe_and_a_host_does_not() -> None:
    probe = bytes.fromhex("AD00AD00")
    assert decode_all(probe, sources=codec.HOST_TARGETS) == [Packet(codec.MAGIC), Packet(codec.MAGIC)]
    # From a module, 0xAD (odd) cannot start a packet: the host drops it as garbage.
    assert decode_all(probe + bytes.fromhex("0200")) == [Garbage(bytes.fromhex("AD00AD00")), Packet(2)]
