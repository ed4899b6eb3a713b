"""Bad input at the edges: fuzz every handler that takes bytes from the network.

The codec, ring messages, a robot's intake of samples (``Member.heard``) and the
world server's query handler get arbitrary bytes and arbitrary msgpack structures, and
structures close to valid ones (the likeliest attacks). None may raise; the board must
stay well-formed (only members' entries, never one claiming to be the receiver's own from
the network, every value decodable again); every rejection is counted and reported once.
A few thousand cases, a few seconds; ``HYPOTHESIS_PROFILE=long`` runs many more.
"""

from __future__ import annotations

import contextlib
import logging
import os

import msgpack
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from collective.heading import Heading
from collective.mapping import MappingBoard, MappingConfig
from collective.ring import Ring, RingError, Taken, Token, message_from_wire
from collective.member import Member, Say
from collective.sim.models import NOISE
from collective.sim.service import WorldService
from collective.sim.world import load_world
from collective.transport.bodies import BodyServer
from collective.transport.codec import CodecError, decode, decode_entry, encode
from collective.transport.keys import TeamKeys
from collective.transport.link import Sample

settings.register_profile("suite", max_examples=500, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("long", max_examples=50_000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
PROFILE = settings.get_profile(os.environ.get("HYPOTHESIS_PROFILE", "suite"))
#: The stateful handlers cost a fresh board or world per case: fewer cases, more inputs each.
HEAVY = settings(PROFILE, max_examples=max(PROFILE.max_examples // 3, 1))

MEMBERS = ["r1", "r2"]
KEYS = TeamKeys("t")

scalars = st.one_of(st.none(), st.booleans(), st.integers(-2 ** 64, 2 ** 64 - 1), st.floats(),
                    st.text(max_size=12), st.binary(max_size=300))
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.one_of(st.text(max_size=6), st.integers()), inner, max_size=5)),
    max_leaves=20)


def _msgpack(value) -> bytes:
    try:
        return msgpack.packb(value, use_bin_type=True)
    except (OverflowError, ValueError, TypeError):
        return b"\xc1"


ids = st.one_of(st.sampled_from(["r1", "r2", "r9", "t", ""]), st.text(max_size=6))
entries = st.fixed_dictionaries({"v": values, "o": ids, "s": st.one_of(st.integers(-5, 2 ** 64), values),
                                 "t": st.one_of(st.floats(), st.integers(), values)},
                                optional={"w": ids, "d": st.one_of(st.booleans(), values)})
tiles = st.fixed_dictionaries({
    "v": st.fixed_dictionaries({"x": st.integers(-70000, 70000), "y": st.integers(-70000, 70000),
                                "w": st.integers(-1, 40), "h": st.integers(-1, 40),
                                "cells": st.one_of(st.binary(max_size=600), values)}),
    "o": st.sampled_from(MEMBERS), "s": st.integers(0, 2 ** 40), "t": st.floats(0, 2e9)})
tokens = st.fixed_dictionaries({
    "kind": st.sampled_from(["token", "taken", "other"]), "team": ids, "epoch": st.integers(-1, 2 ** 64),
    "seq": st.integers(-1, 2 ** 64), "holder": ids, "by": ids,
    "order": st.one_of(st.lists(ids, max_size=4), values), "vv": st.one_of(st.dictionaries(ids, st.integers()), values)})
payloads = st.one_of(st.binary(max_size=200), values.map(_msgpack), entries.map(_msgpack), tiles.map(_msgpack),
                     tokens.map(_msgpack))
paths = st.one_of(st.sampled_from(["pose", "mode", "map/0/0", "map/1/-1", "track/0", "sonar/front", "heading",
                                   "attention/mapping", "map/999999/0", "x/../y", "", "a/**", "$*"]),
                  st.text(max_size=20))
keys = st.one_of(
    st.builds(lambda r, p: f"collective/t/{r}/bb/{p}", st.sampled_from(["r1", "r2", "r9", "R2", "*"]), paths),
    st.builds(lambda r, k: f"collective/t/{r}/{k}", st.sampled_from(["r1", "r2", "r9"]),
              st.sampled_from(["ring", "alive", "log", "body/sense", "bogus"])),
    st.text(max_size=40))
samples = st.builds(Sample, keys, payloads, st.sampled_from(["put", "put", "put", "delete", "alive", "gone"]))


# -- the codec ---------------------------------------------------------------------------------
@PROFILE
@given(payloads)
def test_decode_never_raises_anything_but_a_codec_error(payload):
    try:
        decode(payload)
    except CodecError:
        pass


@PROFILE
@given(st.sampled_from(MEMBERS + ["r9"]), paths, payloads)
def test_decode_entry_accepts_only_well_formed_entries_of_the_keys_owner(robot, path, payload):
    try:
        entry = decode_entry(robot, path, payload)
    except CodecError as err:
        assert str(err)  # a reason a robot can report
        return
    assert entry.owner == robot and entry.path == path
    again = decode_entry(robot, path, encode(entry.to_wire()))
    assert again.seq == entry.seq and again.owner == entry.owner


def test_oversized_payloads_are_refused_before_parsing():
    try:
        decode(b"\x91" + b"\x00" * (64 * 1024 + 1))
    except CodecError as err:
        assert "limit" in str(err)
    else:
        raise AssertionError("an oversized payload was parsed")


# -- ring messages -------------------------------------------------------------------------------
@PROFILE
@given(st.one_of(tokens, values))
def test_ring_messages_are_validated(wire):
    try:
        message = message_from_wire(wire)
    except RingError:
        return
    assert isinstance(message, (Token, Taken))
    assert message_from_wire(decode(encode(message.to_wire()))) == message


# -- a robot's intake -------------------------------------------------------------------------------
def _robot() -> Member:
    board = MappingBoard(MappingConfig("r1", MEMBERS, (2, 2, Heading.NORTH)))
    board.blackboard.update("pose", [2, 2, 0], "test")
    return Member(KEYS, "r1", board, Ring("t", "r1", MEMBERS, now=1000.0))


@contextlib.contextmanager
def _quiet():
    """Silence the project's loggers for one example, and give them back as they were."""
    logger = logging.getLogger("collective")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


@HEAVY
@given(st.lists(samples, min_size=1, max_size=16))
def test_a_robot_takes_in_anything_without_crashing_or_corrupting_its_board(batch):
    with _quiet():  # thousands of rejections
        _robot_takes_in(batch)


def _robot_takes_in(batch) -> None:
    member = _robot()
    bb = member.board.blackboard
    own_before = {e.path: e.value for e in bb.snapshot() if e.owner == "r1"}
    now = 1000.0
    said: list[Say] = []
    for s in batch:
        now += 0.01
        outputs = member.heard(s.key, s.payload, s.kind, now)
        said += [o for o in outputs if isinstance(o, Say)]
    rejected = [o for o in said if o.kind == "rejected"]
    assert member.intake.rejected == len(rejected) == len(member.intake.reasons)  # each counted, reported once
    for e in bb.snapshot():
        assert e.owner in MEMBERS
        decode_entry(e.owner, e.path, encode(e.to_wire()))  # still a valid entry on the wire
    # Nothing from the network became one of our own entries: a forgery under our name is
    # answered by rewriting what we hold (a tombstone where we held nothing), and said.
    for e in bb.snapshot():
        if e.owner == "r1" and e.path != "team/alive":
            assert (e.value == own_before[e.path]) if e.path in own_before else e.deleted, e
    assert member.stats.forged == len([o for o in said if o.kind == "forged"])
    assert set(bb.version_vector()) <= set(MEMBERS)


def test_every_kind_of_bad_sample_is_rejected_and_counted():
    member = _robot()
    bad = [Sample("garbage", b"", "put"), Sample("collective/t/r9/bb/pose", _msgpack({"v": 1}), "put"),
           Sample("collective/t/r2/bb/pose", b"\xc1", "put"), Sample("collective/t/r2/bb/pose", b"", "delete"),
           Sample("collective/t/r2/bb/pose", _msgpack({"v": [1, 2, 0], "o": "r1", "s": 1, "t": 1.0}), "put"),
           Sample("collective/t/r2/ring", _msgpack({"kind": "token"}), "put")]
    said = [o for s in bad for o in member.heard(s.key, s.payload, s.kind, 1000.0) if isinstance(o, Say)]
    assert member.intake.rejected == len(bad) == len([o for o in said if o.kind == "rejected"])


# -- the world server ----------------------------------------------------------------------------
class FakeQuery:
    """What BodyServer._on_query touches of a zenoh.Query."""

    class _Bytes:
        def __init__(self, data: bytes) -> None:
            self._data = data

        def to_bytes(self) -> bytes:
            return self._data

    class _Selector:
        def __init__(self, key: str) -> None:
            self.key_expr = key

        def __str__(self) -> str:
            return self.key_expr

    def __init__(self, key: str, payload: bytes | None) -> None:
        self.selector = self._Selector(key)
        self.payload = None if payload is None else self._Bytes(payload)
        self.replies: list[bytes] = []
        self.errors: list[bytes] = []

    def reply(self, key, payload, encoding=None) -> None:
        self.replies.append(payload)

    def reply_err(self, payload, encoding=None) -> None:
        assert encoding is not None  # a refusal says it is the world's word, not the network's
        self.errors.append(payload)


class _NoSession:
    def declare_queryable(self, key, handler):
        class Q:
            def undeclare(self) -> None:
                pass
        return Q()


WORLD = load_world("tabletop")
OPS = ["sense", "sonar", "compass", "forward", "turn", "pose", "stop", "fly", ""]
body_args = st.one_of(st.fixed_dictionaries({}, optional={"side": st.one_of(st.sampled_from(["front", "left", "x"]), values),
                                                          "anchor": st.one_of(st.sampled_from(["front", "back", None]), values),
                                                          "direction": st.one_of(st.sampled_from([1, -1, 0, 2]), values)}),
                      values)
queries = st.builds(lambda r, op, args, raw: (f"collective/t/{r}/body/{op}" if r is not None else op,
                                              raw if raw is not None else _msgpack(args)),
                    st.sampled_from(["r1", "r2", "r9", None]), st.sampled_from(OPS), body_args,
                    st.one_of(st.none(), st.binary(max_size=40)))


@HEAVY
@given(st.lists(queries, min_size=1, max_size=12), st.randoms(use_true_random=False))
def test_the_world_answers_every_query_once_and_its_bodies_stay_in_the_world(batch, rnd):
    with _quiet():
        _world_answers(batch, rnd)


def _world_answers(batch, rnd) -> None:
    service = WorldService(WORLD, WORLD.with_robots(2, 1), MEMBERS, NOISE["realistic"], rnd.randint(0, 99))
    physics = service.physics
    server = BodyServer(_NoSession(), KEYS, service.handle)
    errors = 0
    for key, payload in batch:
        q = FakeQuery(key, payload if rnd.random() > 0.05 else None)
        server._on_query(q)
        assert len(q.replies) + len(q.errors) == 1, key  # one answer, always
        errors += len(q.errors)
        for r in q.replies:
            decode(r)
    assert server.rejected == errors
    for x, y in physics.cells:
        assert 0 <= x < WORLD.width and 0 <= y < WORLD.height and not WORLD.blocked[y, x]
    assert len(set(map(tuple, physics.cells))) == len(physics.cells)  # never two bodies in one cell
