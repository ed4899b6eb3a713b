"""The robot's member, without Zenoh: intake, ring turns, publishing, answers, forgeries.

Two or three members are wired to each other by hand: every :class:`Put` one makes is
heard by the others, as Zenoh would deliver it.
"""

from __future__ import annotations

import msgpack

from collective.heading import Heading
from collective.mapping import MappingBoard, MappingConfig
from collective.member import Ask, Intake, Member, Put, Say
from collective.ring import Ring
from collective.transport.codec import decode, encode, encode_entry
from collective.transport.keys import TeamKeys

KEYS = TeamKeys("t")


def _member(name: str, members: list[str], now: float = 1000.0) -> Member:
    board = MappingBoard(MappingConfig(name, members, (2, 2, Heading.NORTH)))
    return Member(KEYS, name, board, Ring("t", name, members, now=now, eager=True))


def _pair(now: float = 1000.0) -> tuple[Member, Member]:
    """Two members that have heard each other's liveliness."""
    r1, r2 = _member("r1", ["r1", "r2"], now), _member("r2", ["r1", "r2"], now)
    for m, other in ((r1, "r2"), (r2, "r1")):
        m.heard(KEYS.alive(other), b"", "alive", now)
    return r1, r2


def _bus(members: list[Member], sender: Member, outputs: list, now: float, drop=lambda key: False) -> None:
    """Carry every put to every other member (like Zenoh), and what that makes them say,
    until nothing more is put (bounded); ``drop`` loses puts on the keys it names."""
    queue = [(sender, o) for o in outputs]
    for _ in range(10_000):
        if not queue:
            return
        frm, o = queue.pop(0)
        if isinstance(o, Ask):
            replies = [r for m in members if m is not frm for r in m.answer(o.selector)]
            queue += [(frm, x) for x in frm.fetched(replies, now)]
        if not isinstance(o, Put) or drop(o.key):
            continue
        for m in members:
            if m is not frm:
                queue += [(m, x) for x in m.heard(o.key, o.payload, "put", now)]
    raise AssertionError("the members never stopped talking")


def _settle(members: list[Member], now: float, rounds: int = 50, drop=lambda key: False) -> float:
    """Let the ring turn for ``rounds`` ticks of 10 ms."""
    for _ in range(rounds):
        for m in members:
            _bus(members, m, m.tick(now), now, drop)
        now += 0.01
    return now


def test_intake_rejects_and_counts_what_is_not_the_teams():
    intake = Intake(KEYS, ["r1", "r2"])
    entry = {"v": [1, 2, 0], "o": "r2", "s": 1, "t": 1.0}
    assert intake.take("collective/t/r2/bb/pose", encode(entry)) is not None
    bad = [("garbage", b"", "put"), ("collective/t/r9/bb/pose", encode(entry), "put"),
           ("collective/t/r2/bb/pose", b"\xc1", "put"), ("collective/t/r2/bb/pose", b"", "delete"),
           ("collective/t/r1/bb/pose", encode(entry), "put"),  # r2's entry on r1's key
           ("collective/t/r2/ring", encode({"kind": "taken", "team": "t", "epoch": 1, "seq": 1, "by": "r1"}), "put")]
    for key, payload, kind in bad:
        assert intake.take(key, payload, kind) is None
    assert intake.rejected == len(bad) == len(intake.reasons)
    assert any("r1's key" in r or "on 'r1'" in r for r in intake.reasons)
    assert any("ring message from 'r1'" in r for r in intake.reasons)


def test_two_members_take_turns_and_each_gets_the_others_entries():
    r1, r2 = _pair()
    now = 1000.0
    r1.board.blackboard.put("status", "hello from r1", "test")
    r2.board.blackboard.put("status", "hello from r2", "test")
    now = _settle([r1, r2], now)
    assert r2.board.blackboard.read("status", owner="r1") == "hello from r1"
    assert r1.board.blackboard.read("status", owner="r2") == "hello from r2"
    assert r1.ring.stats.turns >= 1 and r2.ring.stats.turns >= 1
    assert r1.stats.hops >= 1 and r1.stats.published_bytes > 0


def test_the_next_deadline_is_now_when_something_is_new_and_later_when_idle():
    m = _member("r1", ["r1"])
    now = 1000.0
    assert m.next_deadline(now) <= now  # eager: the first token is due at once
    m.tick(now)  # issues and holds it, alone
    idle = m.next_deadline(now)
    assert idle > now
    m.board.blackboard.put("status", "news", "test")
    assert m.next_deadline(now) == now  # new entries: publish at once


def test_a_member_answers_queries_by_key_expression():
    m = _member("r1", ["r1", "r2"])
    m.board.blackboard.put("status", "x", "test")
    keys = {k for k, _ in m.answer("collective/t/r1/bb/**")}
    assert "collective/t/r1/bb/status" in keys and "collective/t/r1/bb/pose" in keys
    assert m.answer("collective/t/r2/bb/**") == []
    assert [k for k, _ in m.answer("collective/t/*/bb/status")] == ["collective/t/r1/bb/status"]


def test_a_forged_entry_under_my_name_is_said_and_overwritten_above_the_forger():
    r1, r2 = _pair()
    now = 1000.0
    r1.board.blackboard.put("status", "the truth", "test")
    now = _settle([r1, r2], now)
    forged = encode({"v": "a lie", "o": "r1", "s": 10 ** 9, "t": now})
    r2.heard("collective/t/r1/bb/status", forged, "put", now)  # r2 believes it: newest seq
    assert r2.board.blackboard.read("status", owner="r1") == "a lie"
    said = r1.heard("collective/t/r1/bb/status", forged, "put", now)
    assert any(isinstance(o, Say) and o.kind == "forged" for o in said)
    assert r1.board.blackboard.entry("status").seq > 10 ** 9
    _settle([r1, r2], now)
    assert r2.board.blackboard.read("status", owner="r1") == "the truth"


def test_a_member_asks_for_what_the_token_says_it_lacks_and_merges_the_replies():
    r1, r2 = _pair()
    now = 1000.0
    r2.board.blackboard.put("status", "missed", "test")
    # r2's status never reaches r1 (a dropped sample): its token says what r1 lacks.
    _settle([r1, r2], now, drop=lambda key: key.endswith("r2/bb/status"))
    assert r1.board.blackboard.read("status", owner="r2") == "missed"


def test_entries_no_path_of_the_task_covers_are_said_with_a_hint_once():
    m = _member("r1", ["r1", "r2"])
    other = [(f"collective/t/r2/bb/plan/{k}", encode({"v": k, "o": "r2", "s": k + 1, "t": 1.0})) for k in range(2)]
    said = [o.message for o in m.fetched(other, 1000.0) if isinstance(o, Say)]
    assert len(said) == 2 and all("r2/plan/" in line and "no path of this task's schema" in line for line in said)
    assert "a teammate running another task?" in said[0] and "another task" not in said[1], said


def test_a_robot_outside_the_members_a_robot_was_given_is_refused_with_a_hint():
    m = _member("r1", ["r1", "r2"])
    said = [o.message for o in m.fetched([("collective/t/r3/bb/pose", encode({"v": [1, 1, 0], "o": "r3", "s": 1,
                                                                                "t": 1.0}))], 1000.0)
            if isinstance(o, Say)]
    assert m.intake.rejected == 1 and len(said) == 1, said
    assert "'r3' is not a member of team 't' ['r1', 'r2'] (do all the robots' TOMLs list the same members?)" in said[0]


def test_fetched_replies_are_checked_like_samples():
    m = _member("r1", ["r1", "r2"])
    bad = [("collective/t/r2/bb/pose", msgpack.packb({"v": "nowhere", "o": "r2", "s": 3, "t": 1.0})),
           ("collective/t/r9/bb/pose", encode({"v": [1, 1, 0], "o": "r9", "s": 1, "t": 1.0}))]
    said = m.fetched(bad, 1000.0)
    assert m.intake.rejected == 2 and len([o for o in said if isinstance(o, Say)]) == 2
    assert m.board.blackboard.read("pose", owner="r2") is None


def test_published_entries_decode_to_what_the_board_holds():
    m = _member("r1", ["r1"])
    m.board.blackboard.put("status", "x", "test")
    puts = [o for o in m.tick(1000.0) + m.tick(1000.01) if isinstance(o, Put) and "/bb/" in o.key]
    status = [o for o in puts if o.key.endswith("/status")]
    assert status and decode(status[0].payload)["v"] == "x"
    assert status[0].payload == encode_entry(m.board.blackboard.entry("status"))


def test_a_token_is_announced_without_the_board_and_the_entries_behind_it_finish_the_turn():
    from collective.member import ring_first

    keys = ["collective/t/r2/bb/pose", "collective/t/r2/ring", "collective/t/bb/alive", "collective/t/r3/bb/map/0/0"]
    assert ring_first(keys, str) == (["collective/t/r2/ring"],
                                     ["collective/t/r2/bb/pose", "collective/t/bb/alive", "collective/t/r3/bb/map/0/0"])
    # r1 passes the token with its new entries just ahead of it; r2 hears the token first.
    members = ["r1", "r2"]
    r1 = _member("r1", members)
    board = MappingBoard(MappingConfig("r2", members, (2, 2, Heading.NORTH)))
    r2 = Member(KEYS, "r2", board, Ring("t", "r2", members, now=1000.0, in_flight=0.05))
    now = 1000.0
    for m, other in ((r1, "r2"), (r2, "r1")):
        m.heard(KEYS.alive(other), b"", "alive", now)
    r1.board.blackboard.put("status", "news", "test")
    puts = [o for o in r1.tick(now) if isinstance(o, Put)]
    token = [p for p in puts if p.key.endswith("/ring")][-1]
    seq = r2.board.blackboard.seq
    said = r2.heard_ring(token.key, token.payload, now)
    assert [o.key for o in said] == [KEYS.ring("r2")] and decode(said[0].payload)["kind"] == "taken"
    assert r2.board.blackboard.seq == seq and r2.holding  # the board untouched; the turn not done
    assert r2.tick(now) == []  # r1's entries are not in yet: wait for them
    outputs = r2.heard_all([(p.key, p.payload, "put") for p in puts if not p.key.endswith("/ring")], now + 0.001)
    assert r2.board.blackboard.read("status", owner="r1") == "news"
    passed = [o for o in outputs if isinstance(o, Put) and o.key == KEYS.ring("r2")]
    assert passed and decode(passed[-1].payload)["holder"] == "r1" and not r2.holding
    assert not any(isinstance(o, Ask) for o in said + outputs)
    entry = next(p for p in puts if p.key == "collective/t/r1/bb/status")
    said = r2.heard_ring(entry.key, entry.payload, now)  # not a ring sample: refused, and said
    assert r2.intake.rejected == 1 and any(isinstance(o, Say) and "not a ring message" in o.message for o in said)


def test_entries_taken_in_without_the_ring_are_merged_and_rejections_said_later():
    r1, r2 = _pair()
    r1.board.blackboard.put("status", "news", "test")
    puts = [o for o in r1.tick(1000.0) if isinstance(o, Put) and "/bb/" in o.key]
    ring_before = (r2.ring.holding, r2.ring.awaiting, r2.ring.newest)
    bad = ("collective/t/r1/bb/status", b"\xc1", "put")  # not msgpack
    said = r2.heard_entries([(p.key, p.payload, "put") for p in puts] + [bad, (KEYS.ring("r1"), b"", "put")])
    assert r2.board.blackboard.read("status", owner="r1") == "news"
    assert said == [] and (r2.ring.holding, r2.ring.awaiting, r2.ring.newest) == ring_before
    assert r2.intake.rejected == 2  # the garbage, and a ring sample taken as an entry
    later = r2.tick(1000.0)
    assert sum(isinstance(o, Say) and o.kind == "rejected" for o in later) == 2
