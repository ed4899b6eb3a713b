"""The zenoh-cli ``msgpack`` decoder: unit tests on real payloads, and the real ``zenoh`` command.

The end-to-end tests run the ``zenoh`` console script that zenoh-cli installs next to the
interpreter (``.venv/bin`` in CI, ``/tmp/venv/bin`` here) against a Zenoh session this test
opens on loopback, with multicast scouting off on both sides, so nothing leaves the machine.
"""

from __future__ import annotations

import json
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from collective.transport.zenoh_cli_codec import MAX_LINE, decode_msgpack

T0 = 1_767_225_600.25  # 2026-01-01T00:00:00.250Z: a fixed unix time, so lines are exact
TEAM = "t"


def pack(value: Any) -> bytes:
    """Bytes as the robots put them (msgpack, binary as bin: README, "The key space")."""
    return msgpack.packb(value, use_bin_type=True)


def entry(value: Any, owner: str = "r1", seq: int = 1, **extra: Any) -> bytes:
    return pack({"v": value, "o": owner, "s": seq, "t": T0, **extra})


def tile(x: int = 16, y: int = 0, unknown: int = 200, empty: int = 50, full: int = 6) -> dict[str, Any]:
    cells = b"\xff" * unknown + b"\x00" * empty + b"\x01" * full
    return {"x": x, "y": y, "w": 16, "h": 16, "cells": cells}


TOKEN = {"kind": "token", "team": TEAM, "epoch": 3, "seq": 41, "holder": "r2",
         "order": ["r1", "r2", "r3"], "vv": {"r1": 12, "r2": 9}}


# -- unit tests on real payloads -------------------------------------------------------------
def test_the_entry_point_is_what_zenoh_cli_loads() -> None:
    # zenoh-cli's gather_plugins() reads this group and keys --decoder choices by name.
    (plugin,) = [ep for ep in entry_points(group="zenoh_cli.codecs.decoders") if ep.name == "msgpack"]
    assert plugin.load() is decode_msgpack


def test_an_entry_shows_owner_seq_time_and_value() -> None:
    line = decode_msgpack("collective/t/r1/bb/heading", entry(1.5, seq=12))
    assert line == "o=r1 s=12 t=2026-01-01T00:00:00.250Z v=1.5"


def test_an_entry_shows_its_writer_and_deletion() -> None:
    line = decode_msgpack("collective/t/r1/bb/status", entry("exploring", seq=3, w="r2"))
    assert line == 'o=r1 s=3 t=2026-01-01T00:00:00.250Z w=r2 v="exploring"'
    line = decode_msgpack("collective/t/r1/bb/pose", entry(None, seq=4, d=True))
    assert line == "o=r1 s=4 t=2026-01-01T00:00:00.250Z deleted v=null"


def test_a_structured_value_is_compact_with_bytes_as_sizes() -> None:
    value = {"x": 1, "y": -2.5, "blob": b"\x00" * 40, "tags": ["a", "b"], "ok": True}
    line = decode_msgpack("collective/t/r1/bb/attention/wander", entry(value))
    assert line.endswith('v={"x":1,"y":-2.5,"blob":<40 bytes>,"tags":["a","b"],"ok":true}')


def test_a_tile_is_summarised_not_dumped() -> None:
    line = decode_msgpack("collective/t/r1/bb/map/1/0", entry(tile(), seq=13))
    assert line == ("o=r1 s=13 t=2026-01-01T00:00:00.250Z "
                    "v=tile@(16,0) 16x16 unknown=200 empty=50 full=6")


def test_a_bad_tile_says_what_is_wrong() -> None:
    bad = {"x": -32, "y": 48, "w": 16, "h": 16, "cells": b"\x05" * 3 + b"\x00" * 10}
    line = decode_msgpack("collective/t/r1/bb/map/-2/3", entry(bad))
    assert "tile@(-32,48) 16x16 unknown=0 empty=10 full=0 other=3 (cells are 13 bytes)" in line
    line = decode_msgpack("collective/t/r1/bb/map/0/0", entry({"x": 0, "y": 0, "cells": [1, 2]}))
    assert "cells=[1,2] (not bytes)" in line


def test_a_time_that_is_not_a_unix_time_prints_as_is() -> None:
    for stamp, shown in [(12.5, "t=12.5"), (float("nan"), "t=nan"), ("noon", 't="noon"')]:
        line = decode_msgpack("collective/t/r1/bb/x", pack({"v": 1, "o": "r1", "s": 1, "t": stamp}))
        assert shown in line


def test_the_ring_token_and_taken_notice_are_compact() -> None:
    assert decode_msgpack("collective/t/r2/ring", pack(TOKEN)) == (
        "token team=t epoch=3 seq=41 holder=r2 order=[r1,r2,r3] vv={r1:12,r2:9}")
    taken = {"kind": "taken", "team": TEAM, "epoch": 3, "seq": 41, "by": "r2"}
    assert decode_msgpack("collective/t/r1/ring", pack(taken)) == "taken team=t epoch=3 seq=41 by=r2"


def test_a_malformed_ring_message_is_shown_and_flagged() -> None:
    line = decode_msgpack("collective/t/r1/ring", pack({"kind": "token", "epoch": -1, "order": "r1",
                                                        "Evil\nKey": 1}))
    assert line == 'token epoch=-1 order=r1 "Evil\\nKey"=1'
    assert decode_msgpack("collective/t/r1/ring", pack([1, 2])) == "(not a ring message) [1,2]"


def test_log_lines_are_text_or_compact_maps() -> None:
    assert decode_msgpack("collective/t/r1/log", pack("rejected tile\nfrom r9")) == "rejected tile\\nfrom r9"
    event = {"event": "rejected", "key": "collective/t/r9/bb/map/0/0", "reason": "huge tile"}
    assert decode_msgpack("collective/t/r1/log", pack(event)) == (
        '{"event":"rejected","key":"collective/t/r9/bb/map/0/0","reason":"huge tile"}')


def test_msgpack_of_the_wrong_shape_on_an_entry_key_is_flagged() -> None:
    assert decode_msgpack("collective/t/r1/bb/heading", pack([1, 2, 3])) == "(not an entry) [1,2,3]"
    assert decode_msgpack("collective/t/r1/bb/heading", pack({"v": 1})) == '(not an entry) {"v":1}'


def test_other_msgpack_prints_as_compact_json_like_text() -> None:
    assert decode_msgpack("elsewhere/x", pack({"a": [1, None, b"xyz"]})) == '{"a":[1,null,<3 bytes>]}'
    assert decode_msgpack("collective/t/r1/body/move", pack(7)) == "7"
    # Keys that Python dicts cannot hold (arrays, maps) still show.
    assert decode_msgpack("x", pack({(1, 2): {b"k": float("inf")}})) == "{[1,2]:{<1 bytes>:inf}}"
    assert decode_msgpack("x", msgpack.packb(msgpack.ExtType(5, b"abc"))) == "<ext 5: 3 bytes>"


def test_big_and_deep_values_stay_bounded() -> None:
    line = decode_msgpack("x", pack(list(range(1000))))
    assert line.endswith(",31,...+968]")
    deep: Any = 1
    for _ in range(200):
        deep = [deep]
    assert "[...]" in decode_msgpack("x", pack(deep))
    assert len(decode_msgpack("x", pack("y" * 100_000))) <= MAX_LINE + 30


@pytest.mark.parametrize("payload, reason", [
    (b"hello world", '11 bytes "hello world" (trailing bytes after a value)'),
    (b"\xc1", "1 bytes 0xc1 (invalid first byte)"),
    (b"\xdb\xff\xff\xff\xff", "5 bytes 0xdbffffffff (truncated)"),
    (b"\x91" * 5000, "5000 bytes 0x" + "91" * 24 + "... (nested too deep)"),
])
def test_garbage_is_one_clear_line(payload: bytes, reason: str) -> None:
    assert decode_msgpack("collective/t/r1/bb/heading", payload) == f"<not msgpack: {reason}>"


def test_invalid_utf8_is_replaced_not_fatal() -> None:
    assert decode_msgpack("x", b"\xa2\xff\xfe") == '"\ufffd\ufffd"'


def test_empty_and_odd_payload_types() -> None:
    # zenoh-cli hands a delete sample's empty payload to the decoder as well.
    assert decode_msgpack("collective/t/r1/bb/heading", b"") == "<empty payload>"
    assert decode_msgpack("x", object()) == "<not bytes: object>"
    assert decode_msgpack("x", 5) == "<not bytes: int>"
    assert decode_msgpack("x", bytearray(pack(1))) == decode_msgpack("x", memoryview(pack(1))) == "1"


def test_zenoh_keyexpr_and_zbytes_are_accepted() -> None:
    line = decode_msgpack(zenoh.KeyExpr("collective/t/r1/bb/heading"), zenoh.ZBytes(entry(2.0, seq=5)))
    assert line == "o=r1 s=5 t=2026-01-01T00:00:00.250Z v=2.0"


KEYS = st.sampled_from(["collective/t/r1/bb/heading", "collective/t/r1/bb/map/0/0",
                        "collective/t/r1/ring", "collective/t/r1/log", "collective/t", "x/y"])
LEAVES = (st.none() | st.booleans() | st.integers(-2 ** 63, 2 ** 64 - 1) | st.floats()
          | st.text(max_size=20) | st.binary(max_size=40))
VALUES = st.recursive(LEAVES, lambda kids: st.lists(kids, max_size=5)
                      | st.dictionaries(st.text(max_size=8) | st.sampled_from(list("vostwdc")), kids, max_size=5),
                      max_leaves=30)


def one_line(text: object) -> bool:
    return isinstance(text, str) and "\n" not in text and "\r" not in text and len(text) <= MAX_LINE + 30


@settings(max_examples=300, deadline=None)
@given(KEYS, st.binary(max_size=300))
def test_random_bytes_never_raise(key: str, payload: bytes) -> None:
    assert one_line(decode_msgpack(key, payload))


@settings(max_examples=300, deadline=None)
@given(KEYS, VALUES, st.booleans())
def test_random_msgpack_never_raises(key: str, value: Any, as_entry: bool) -> None:
    payload = pack({"v": value, "o": "r1", "s": 1, "t": T0} if as_entry else value)
    assert one_line(decode_msgpack(key, payload))


# -- the real `zenoh` command against a team's traffic ---------------------------------------
ZENOH = Path(sys.executable).with_name("zenoh")
#: zenoh-cli's global flags for a loopback-only monitor: a client (it listens on nothing)
#: that connects to the given endpoint and does no multicast scouting.
NO_SCOUTING = ["--cfg", "scouting/multicast/enabled:false"]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture(scope="module")
def team() -> Iterator[tuple[zenoh.Session, str]]:
    """A Zenoh peer standing in for a robot: listening on loopback, scouting off.

    It holds r1's liveliness token and answers ``get`` on r1's board, as robots do.
    """
    assert ZENOH.exists(), f"{ZENOH} missing: install the test extra (pip install -e '.[test]')"
    for _ in range(5):  # the free port may be taken between probing and binding it
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        config = zenoh.Config()
        config.insert_json5("mode", '"peer"')
        config.insert_json5("listen/endpoints", json.dumps([endpoint]))
        config.insert_json5("scouting/multicast/enabled", "false")
        try:
            session = zenoh.open(config)
        except zenoh.ZError:
            continue
        break
    else:
        pytest.fail("could not listen on a loopback port")
    with session:
        board = {"collective/t/r1/bb/heading": entry(1.5, seq=12),
                 "collective/t/r1/bb/map/1/0": entry(tile(), seq=13)}

        def answer(query: zenoh.Query) -> None:
            for key, payload in board.items():
                if query.key_expr.intersects(zenoh.KeyExpr(key)):
                    query.reply(key, payload)

        alive = session.liveliness().declare_token("collective/t/r1/alive")
        queryable = session.declare_queryable("collective/t/r1/bb/**", answer)
        yield session, endpoint
        queryable.undeclare()
        alive.undeclare()


def zenoh_cli(endpoint: str, *command: str) -> list[str]:
    return [str(ZENOH), "--mode", "client", "--connect", endpoint, *NO_SCOUTING, *command]


def run(endpoint: str, *command: str) -> list[str]:
    """Run a one-shot zenoh-cli command; its stdout lines."""
    done = subprocess.run(zenoh_cli(endpoint, *command), capture_output=True, text=True, timeout=20)
    assert done.returncode == 0, done.stderr
    return done.stdout.splitlines()


def test_zenoh_subscribe_prints_readable_lines(team: tuple[zenoh.Session, str]) -> None:
    session, endpoint = team
    expected = {
        "collective/t/r1/bb/heading o=r1 s=12 t=2026-01-01T00:00:00.250Z v=1.5",
        "collective/t/r1/bb/map/1/0 o=r1 s=13 t=2026-01-01T00:00:00.250Z "
        "v=tile@(16,0) 16x16 unknown=200 empty=50 full=6",
        "collective/t/r2/ring token team=t epoch=3 seq=41 holder=r2 order=[r1,r2,r3] vv={r1:12,r2:9}",
        "collective/t/r1/log rejected entry from r9",
        "collective/t/r9/bb/heading <not msgpack: 4 bytes 0xdeadbeef (truncated)>",
    }
    puts = [("collective/t/r1/bb/heading", entry(1.5, seq=12)),
            ("collective/t/r1/bb/map/1/0", entry(tile(), seq=13)),
            ("collective/t/r2/ring", pack(TOKEN)),
            ("collective/t/r1/log", pack("rejected entry from r9")),
            ("collective/t/r9/bb/heading", b"\xde\xad\xbe\xef")]
    proc = subprocess.Popen(zenoh_cli(endpoint, "subscribe", "-k", "collective/**", "--decoder", "msgpack",
                                      "--line", "{key} {value}"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()
    # A thread reads, so the loop below never blocks on a silent subscriber.
    reader = threading.Thread(target=lambda: [lines.put(line.rstrip("\n")) for line in proc.stdout], daemon=True)
    reader.start()
    seen: set[str] = set()
    try:
        # Samples put before the subscriber has connected are lost, so keep putting the same
        # ones until every line has shown up; the deadline only bounds a broken run.
        deadline = time.monotonic() + 15
        while not expected <= seen and time.monotonic() < deadline and proc.poll() is None:
            for key, payload in puts:
                session.put(key, payload, encoding=zenoh.Encoding("application/msgpack"))
            try:
                while True:
                    seen.add(lines.get(timeout=0.1))
            except queue.Empty:
                pass
    finally:
        proc.send_signal(signal.SIGINT)  # zenoh-cli exits cleanly on KeyboardInterrupt
        try:
            _, err = proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    assert expected <= seen, f"missing {expected - seen}; got {sorted(seen)}; stderr {err}"
    assert "Decoder (msgpack) failed" not in err


def test_zenoh_get_prints_a_robots_board(team: tuple[zenoh.Session, str]) -> None:
    _, endpoint = team
    lines = run(endpoint, "get", "-s", "collective/t/r1/bb/**", "--decoder", "msgpack", "--line", "{key} {value}")
    assert sorted(lines) == [
        "collective/t/r1/bb/heading o=r1 s=12 t=2026-01-01T00:00:00.250Z v=1.5",
        "collective/t/r1/bb/map/1/0 o=r1 s=13 t=2026-01-01T00:00:00.250Z "
        "v=tile@(16,0) 16x16 unknown=200 empty=50 full=6",
    ]


def test_zenoh_liveliness_get_lists_who_is_alive(team: tuple[zenoh.Session, str]) -> None:
    _, endpoint = team
    lines = run(endpoint, "liveliness", "get", "-k", "collective/t/*/alive", "-t", "5")
    assert [(json.loads(line)["key"], json.loads(line)["status"]) for line in lines] == [
        ("collective/t/r1/alive", "ALIVE")]
