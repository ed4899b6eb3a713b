"""The blackboard's routines, versions, deltas and merge."""

import asyncio

import pytest

from collective.blackboard import Blackboard, Entry, EntryError
from collective.board_events import AsyncChanges


def clock_from(start: float = 100.0):
    t = [start]

    def clock() -> float:
        t[0] += 1.0
        return t[0]
    return clock


def test_put_replaces_and_read_returns_latest():
    bb = Blackboard("r1", clock_from())
    first = bb.put("sonar/front", 40, "sensors")
    second = bb.put("sonar/front", 24, "sensors")
    assert bb.read("sonar/front") == 24
    assert second.seq == first.seq + 1
    assert bb.entry("sonar/front").writer == "sensors"
    assert bb.entry("sonar/front").time > first.time


def test_take_removes_and_returns_and_the_removal_travels():
    bb = Blackboard("r1", clock_from())
    bb.put("motion", "forward")
    assert bb.take("motion") == "forward"
    assert bb.read("motion") is None
    assert bb.take("motion") is None
    other = Blackboard("r2")
    other.merge(bb.delta({}))
    assert other.read("motion", owner="r1") is None
    assert other.version_vector()["r1"] == bb.version_vector()["r1"]


def test_update_writes_only_changes():
    bb = Blackboard("r1")
    assert bb.update("heading", "NORTH") is not None
    assert bb.update("heading", "NORTH") is None
    assert bb.update("heading", "EAST").seq == 2


def test_sections_group_by_prefix_and_owner():
    bb = Blackboard("r1")
    for side, r in (("front", 10), ("back", 20)):
        bb.put(f"sonar/{side}", r)
    bb.put("sonarx", 1)
    assert bb.section("sonar") == {"sonar/front": 10, "sonar/back": 20}
    other = Blackboard("r2")
    other.put("sonar/front", 5)
    other.merge(bb.delta({}))
    assert other.section("sonar", owner="*") == {("r2", "sonar/front"): 5, ("r1", "sonar/front"): 10,
                                                 ("r1", "sonar/back"): 20}


def test_delta_since_version_vector_holds_only_newer_entries():
    bb = Blackboard("r1")
    bb.put("a", 1)
    bb.put("b", 2)
    seen = bb.version_vector()
    bb.put("a", 3)
    bb.put("c", 4)
    delta = bb.delta(seen)
    assert [(e.path, e.value) for e in delta] == [("a", 3), ("c", 4)]
    assert bb.delta(bb.version_vector()) == []


def test_merge_newer_wins_stale_is_dropped_own_is_never_overwritten():
    r1, r2 = Blackboard("r1"), Blackboard("r2")
    r2.put("pose", [0, 0, 0])
    old = r2.delta({})
    r2.put("pose", [1, 0, 0])
    new = r2.delta({})
    result = r1.merge(new)
    assert [e.value for e in result.accepted] == [[1, 0, 0]]
    late = r1.merge(old)  # a stale copy relayed late
    assert late.stale and not late.accepted
    assert r1.read("pose", owner="r2") == [1, 0, 0]
    r1.put("pose", [5, 5, 1])
    forged = Entry("pose", [9, 9, 0], "r1", 999, 0.0)
    result = r1.merge([forged])
    assert result.rejected and r1.read("pose") == [5, 5, 1]


def test_merge_out_of_order_keeps_delta_complete():
    r2 = Blackboard("r2")
    for i in range(5):
        r2.put(f"k{i}", i)
    entries = r2.delta({})
    r1 = Blackboard("r1")
    r1.merge(list(reversed(entries)))
    relay = Blackboard("r3")
    relay.merge(r1.delta({}))
    assert relay.section("k", owner="r2") == {} and relay.read("k4", owner="r2") == 4
    assert [e.seq for e in r1.delta({"r2": 2})] == [3, 4, 5]


def test_snapshot_lists_every_entry_including_tombstones():
    bb = Blackboard("r1")
    bb.put("x", 1)
    bb.put("y", 2)
    bb.take("x")
    snap = bb.snapshot()
    assert {(e.path, e.deleted) for e in snap} == {("x", True), ("y", False)}


@pytest.mark.parametrize("wire, message", [
    ([1, 2], "must be a map"),
    ({"v": 1, "o": "r1", "s": 1}, "lacks"),
    ({"v": 1, "o": "R1!", "s": 1, "t": 0.0}, "not a robot id"),
    ({"v": 1, "o": "r1", "s": 0, "t": 0.0}, "positive integer"),
    ({"v": 1, "o": "r1", "s": True, "t": 0.0}, "positive integer"),
    ({"v": 1, "o": "r1", "s": 1, "t": float("nan")}, "finite"),
    ({"v": 1, "o": "r1", "s": 1, "t": 0.0, "d": "yes"}, "wrong type"),
])
def test_malformed_wire_entries_are_rejected_with_a_reason(wire, message):
    with pytest.raises(EntryError, match=message):
        Entry.from_wire("pose", wire)


def test_wire_round_trip_and_bad_paths():
    bb = Blackboard("r1")
    e = bb.put("map/0/-1", {"x": 0}, "mapping")
    assert Entry.from_wire(e.path, e.to_wire()) == e
    with pytest.raises(EntryError):
        Entry.from_wire("../etc", e.to_wire())
    with pytest.raises(EntryError):
        bb.put("Bad Path", 1)
    with pytest.raises(EntryError):
        Blackboard("Not An Id")


def test_listeners_see_every_change_and_can_unsubscribe():
    bb = Blackboard("r1")
    seen = []
    stop = bb.subscribe(seen.append)
    bb.put("a", 1)
    bb.take("a")
    stop()
    bb.put("b", 2)
    assert [(e.path, e.deleted) for e in seen] == [("a", False), ("a", True)]


def test_async_changes_deliver_entries_in_order():
    async def main():
        bb = Blackboard("r1")
        with AsyncChanges(bb, prefix="sonar/") as changes:
            bb.put("sonar/front", 1)
            bb.put("heading", "NORTH")
            bb.put("sonar/back", 2)
            got = [await asyncio.wait_for(changes.get(), 1.0) for _ in range(2)]
            assert changes.pending() == 0
        return [(e.path, e.value) for e in got]
    assert asyncio.run(main()) == [("sonar/front", 1), ("sonar/back", 2)]


def test_digests_agree_exactly_when_the_same_versions_are_held():
    r2 = Blackboard("r2")
    for i in range(6):
        r2.put(f"k{i % 3}", i)
    entries = r2.delta({})
    a, b, c = Blackboard("r1"), Blackboard("r3"), Blackboard("r4")
    a.merge(entries)
    b.merge(list(reversed(entries)))
    assert a.digests()["r2"] == b.digests()["r2"] == r2.digests()["r2"]
    c.merge(entries[:-1])  # the newest version of one path is missing...
    c.merge([e for e in entries if e.path != entries[-1].path][-1:])
    assert c.digests()["r2"] != r2.digests()["r2"]
    c.merge(entries[-1:])
    assert c.digests()["r2"] == r2.digests()["r2"]


def _team_of(names: list[str]) -> dict[str, Blackboard]:
    return {n: Blackboard(n, clock_from()) for n in names}


def test_adopting_a_publication_is_merging_its_new_entries():
    boards = _team_of(["r1", "r2", "r3"])
    r1 = boards["r1"]
    r1.put("pose", [1, 2, 0])
    r1.put("sonar/front", 40)
    first = r1.publication()
    for other in ("r2", "r3"):
        boards[other].adopt(first, checked=True)
    r1.put("sonar/front", 24)
    r1.take("pose")
    second = r1.publication(first.top)
    assert [e.path for e in second.delta] == ["sonar/front", "pose"]
    by_merge = Blackboard("r9", clock_from())
    by_merge.merge(r1.delta({}))
    for other in ("r2", "r3"):
        result = boards[other].adopt(second, checked=True)
        assert result.accepted == second.delta
        b = boards[other]
        assert b.read("sonar/front", "r1") == 24 and b.read("pose", "r1") is None
        assert b.version_vector()["r1"] == by_merge.version_vector()["r1"] == r1.seq
        assert b.digests()["r1"] == by_merge.digests()["r1"] == r1.digests()["r1"]
        assert b.delta({}, owners=["r1"]) == by_merge.delta({}, owners=["r1"])


def test_an_adopted_section_is_copied_before_the_board_changes_it():
    boards = _team_of(["r1", "r2", "r3"])
    boards["r1"].put("sonar/front", 40)
    pub = boards["r1"].publication()
    boards["r2"].adopt(pub, checked=True)
    boards["r3"].adopt(pub, checked=True)
    # r2 hears a newer entry of r1 on its own (over the network, say): r3 and the
    # publication must not see it.
    newer = Entry("sonar/front", 12, "r1", 5, 200.0)
    assert boards["r2"].merge([newer]).accepted == [newer]
    assert boards["r2"].read("sonar/front", "r1") == 12
    assert boards["r3"].read("sonar/front", "r1") == 40 and pub.section["sonar/front"].value == 40


def test_a_board_behind_the_publication_merges_what_it_lacks_and_bad_entries_are_refused():
    def no_negatives(e: Entry) -> str | None:
        return "negative" if isinstance(e.value, int) and e.value < 0 else None

    r1 = Blackboard("r1", clock_from())
    late = Blackboard("r2", clock_from(), validator=no_negatives)
    r1.put("a", 1)
    first = r1.publication()
    r1.put("b", 2)
    r1.put("c", -3)
    second = r1.publication(first.top)
    result = late.adopt(second)  # never saw the first one, and must check for itself
    assert {e.path for e in result.accepted} == {"a", "b"} and [e.path for e, _ in result.rejected] == ["c"]
    assert late.read("a", "r1") == 1 and late.read("c", "r1") is None
    assert late.refused(second.delta) == [(second.delta[-1], "negative")]


def test_listeners_hear_only_the_paths_they_ask_for():
    r1, r2 = Blackboard("r1", clock_from()), Blackboard("r2", clock_from())
    heard: list[str] = []
    everything: list[str] = []
    r2.subscribe(lambda e: heard.append(e.path), ("pose", "map/"))
    r2.subscribe(lambda e: everything.append(e.path))
    for path in ("pose", "sonar/left", "map/0/0", "mode"):
        r1.put(path, 1)
    r2.adopt(r1.publication(), checked=True)
    r2.merge([Entry("map/1/0", 1, "r3", 1, 1.0), Entry("winner", "x", "r3", 2, 1.0)])
    assert heard == ["pose", "map/0/0", "map/1/0"]
    assert everything == ["pose", "sonar/left", "map/0/0", "mode", "map/1/0", "winner"]


def test_a_value_the_network_cannot_carry_is_refused_at_the_put_and_nothing_is_written():
    import numpy as np

    from collective.blackboard import MAX_VALUE_BYTES

    b = Blackboard("r1")
    for good in (None, True, -2 ** 63, 2 ** 64 - 1, 1.5, "s" * 100, b"\x00", [1, (2.0, None)], {"k": {"j": [b"x"]}}):
        b.put("v", good)
        assert b.read("v") == good
    seq = b.seq
    for bad, said in (({1, 2}, "can not serialize 'set' object"), (np.int64(3), "numpy.int64"),
                      (2 ** 64, "out of range"), ([1, {2}], "'set'"), ("x" * MAX_VALUE_BYTES, "packs to"),
                      (bytes(MAX_VALUE_BYTES), "a teammate takes at most")):
        with pytest.raises(EntryError, match=said):
            b.put("v", bad)
    assert b.seq == seq and b.read("v") == {"k": {"j": [b"x"]}}  # nothing was written
