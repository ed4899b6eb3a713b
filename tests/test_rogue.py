"""A rogue session puts garbage on a running team's key space; the team shrugs it off."""

import math
import threading
import time

import msgpack
import zenoh

from collective.sim.team import SimOptions
from collective.sim.world import load_world
from collective.sim.zenoh_team import ZenohTeam, free_endpoint
from collective.transport.config import ZenohSettings

P = "collective/sim"


def pack(value) -> bytes:
    return msgpack.packb(value, use_bin_type=True)


GARBAGE = [
    (f"{P}/r1/bb/pose", b"\xc1\xff\x00 not msgpack"),
    (f"{P}/r1/bb/pose", pack([1, 2, 3])),                                           # wrong shape
    (f"{P}/r1/bb/pose", pack({"v": [0, 0, 0], "o": "r2", "s": 7, "t": 1.0})),      # claims another owner
    (f"{P}/r1/bb/pose", pack({"v": [math.nan, 0, 0], "o": "r1", "s": 10 ** 9, "t": 1.0})),  # NaN
    (f"{P}/r1/bb/map/0/0", pack({"v": {"x": 0, "y": 0, "w": 16, "h": 16, "cells": b"\x00" * 70000},
                                 "o": "r1", "s": 10 ** 9, "t": 1.0})),             # a huge tile
    (f"{P}/r1/bb/map/900000/0", pack({"v": {"x": 14400000, "y": 0, "w": 16, "h": 16, "cells": b"\x00" * 256},
                                      "o": "r1", "s": 10 ** 9, "t": 1.0})),        # out of range
    (f"{P}/r1/bb/track/0", pack({"v": [1, 2, 3], "o": "r1", "s": 10 ** 9, "t": 1.0})),
    (f"{P}/r9/bb/pose", pack({"v": [1, 1, 0], "o": "r9", "s": 1, "t": 1.0})),      # not a member
    (f"{P}/r2/ring", b"\x00\x01\x02"),
    (f"{P}/r1/ring", pack({"kind": "token", "team": "sim", "epoch": 1, "seq": 1, "holder": "r2",
                           "sender": "r1", "order": ["r1", "r2"], "vv": {}})),      # an old epoch
    (f"{P}/r1/ring", pack({"kind": "token", "team": "sim", "epoch": 1, "seq": 1, "holder": "r1",
                           "sender": "r2", "order": ["r1", "r2"], "vv": {}})),      # on the wrong key
]


def test_garbage_on_the_key_space_is_rejected_reported_and_harmless():
    endpoint = free_endpoint()
    team = ZenohTeam(SimOptions(load_world("office"), 2, 1, "none", max_steps=3000), endpoint)
    outcome: dict = {}
    runner = threading.Thread(target=lambda: outcome.update(done=team.run()))
    runner.start()
    rogue = zenoh.open(ZenohSettings(connect=[endpoint]).to_config())
    logs: list[dict] = []
    try:
        rogue.declare_subscriber(f"{P}/*/log", lambda s: logs.append(msgpack.unpackb(s.payload.to_bytes())))
        turning = threading.Event()  # an old-epoch token is only old once the ring has a newer one
        rogue.declare_subscriber(f"{P}/*/ring", lambda s: turning.set() if b"taken" in s.payload.to_bytes() else None)
        assert turning.wait(30), "the team's ring never turned"
        for _ in range(20):  # bounded: twenty rounds of every kind, while the team maps
            if not runner.is_alive():
                break
            for key, payload in GARBAGE:
                rogue.put(key, payload)
            time.sleep(0.02)
        runner.join(timeout=120)
    finally:
        rogue.close()
    assert not runner.is_alive()
    report = team.report(outcome["done"], 0.0)
    assert report["done"] in ("met", "explored") and report["survivors"] == ["r1", "r2"], report
    assert report["coverage"] >= 0.99 and report["accuracy"] >= 0.99
    final = team._board
    assert final.read("pose", owner="r9") is None
    pose = final.read("pose", owner="r1")
    assert all(isinstance(v, int) for v in pose)
    assert all(not p.startswith("map/900000") for p in final.section("map", owner="r1"))
    said = " | ".join(str(entry.get("msg")) for entry in logs)
    for reason in ("not msgpack", "entry must be a map", "claims owner", "not [x, y, heading]", "over the",
                   "not a member", "old epoch", "from 'r2' on 'r1''s key"):
        assert reason in said, reason
    # The owner calls every well-formed entry under its name a forgery and writes over it
    # (a teammate that hears the out-of-range tile before r1's answer also rejects it).
    assert "an entry under my name that I did not write: map/900000/0" in said, said
    assert "an entry under my name that I did not write: pose" in said, said
