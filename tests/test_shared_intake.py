"""What the boards of one process share when they take in a teammate's publication.

A tile is decoded once, its changed cells worked out once, a track chunk's new cells
once; every board still ends up where merging its own copies of the entries, with
nothing shared, would have left it (see the README, "collective sim").
"""

import numpy as np
import pytest

import collective.teammap as teammap
from collective.blackboard import Blackboard, Entry
from collective.grid import TILE, UNKNOWN, Tile
from collective.heading import Heading
from collective.mapping import MappingBoard, MappingConfig
from collective.teammap import MergeRule, TeamMap

TEAM = ["r1", "r2", "r3", "r4", "r5"]


def boards() -> dict[str, MappingBoard]:
    return {r: MappingBoard(MappingConfig(r, TEAM, (i, 0, Heading.NORTH), bound=100)) for i, r in enumerate(TEAM)}


def unshared(entries: list[Entry]) -> list[Entry]:
    """The same entries as a robot over the network hears them: fresh objects, no memo."""
    return [Entry.from_wire(e.path, e.to_wire()) for e in entries]


def sees(b: MappingBoard) -> tuple:
    return (b.map.view.region(-16, -16, 47, 47).tobytes(), b.map.layers["r1"].region(-16, -16, 47, 47).tobytes(),
            sorted(b.team_walked), sorted(b.teammates().items()))


def test_a_publication_taken_in_by_many_boards_is_decoded_once_and_each_board_sees_what_merging_gives(monkeypatch):
    decoded = []
    from_checked = Tile.from_checked.__func__
    monkeypatch.setattr(Tile, "from_checked", classmethod(lambda cls, v: decoded.append(v) or from_checked(cls, v)))
    computed = []
    flatnonzero = np.flatnonzero
    monkeypatch.setattr(teammap.np, "flatnonzero", lambda a: computed.append(1) or flatnonzero(a))
    team = boards()
    sender = team["r1"]
    pubs, base = [], (0, 0)
    for step, (dx, dy) in enumerate([(0, 1), (1, 0), (0, 1)]):
        x, y, h = sender.pose
        sender.map.observe(x, y, dx, dy, 5 + step, True, now=float(step))
        sender.set_pose(x + dx, y + dy, h)
        sender.publish()
        pub = sender.blackboard.publication(base)
        base = pub.top
        pubs.append(pub)
        for r in ("r2", "r3") if step == 0 else ("r2", "r3", "r4"):  # r4 misses the first one: it merges
            team[r].blackboard.adopt(pub, checked=True)
    tiles = [e for pub in pubs for e in pub.delta if e.path.startswith("map/")]
    seen_before = {e.path for e in pubs[0].delta}
    again = [e for pub in pubs[1:] for e in pub.delta if e.path.startswith("map/") and e.path in seen_before]
    assert tiles and again
    assert len(decoded) == len(tiles)  # once per tile entry, not once per board
    # Changed cells once per later version of a tile: r3 and r4 take r2's.
    assert len(computed) == len(again)
    # Twins of the receivers merge copies of the entries, as over the network: nothing shared.
    for r in ("r2", "r3", "r4"):
        twin = boards()[r]
        for pub in pubs:
            twin.blackboard.merge(unshared(pub.delta))
        assert sees(team[r]) == sees(twin), r
        assert team[r].team_walked == sender.own_walked and team[r].map.layer_known("r1") > 0
    assert len(decoded) == 4 * len(tiles)


def test_a_board_that_holds_another_version_of_a_tile_does_not_take_changes_worked_out_for_others():
    before = np.full((TILE, TILE), UNKNOWN, dtype=np.int8)
    before[2, :6] = 0
    before[5, 5] = 0
    other = before.copy()
    other[5, 5] = 1  # a version the second map heard on its own
    after = before.copy()
    after[2, 6:9] = (0, 0, 1)
    v1, v1_elsewhere, v2 = Tile(0, 0, before), Tile(0, 0, other), Tile(0, 0, after)
    shared: dict = {}
    first, second = TeamMap("r2", ["r1", "r2", "r3"]), TeamMap("r3", ["r1", "r2", "r3"])
    first.add_tile("r1", v1, 1.0)
    second.add_tile("r1", v1_elsewhere, 1.0)
    first.add_tile("r1", v2, 2.0, shared)
    second.add_tile("r1", v2, 2.0, shared)
    for m in (first, second):
        assert (m.view.tile(0, 0).cells == after).all() and (m.layers["r1"].tile(0, 0).cells == after).all()


@pytest.mark.parametrize("changed", [3, 40])
def test_a_tile_that_forgets_or_changes_much_is_composed_afresh(changed):
    rng = np.random.default_rng(changed)
    team = ["r1", "r2", "r3"]
    old = rng.integers(-1, 2, (TILE, TILE)).astype(np.int8)
    new = old.copy()
    spots = rng.choice(TILE * TILE, changed, replace=False)
    new.ravel()[spots] = UNKNOWN  # a buggy peer's layer forgets cells
    m, afresh = TeamMap("r3", team), TeamMap("r3", team)
    afresh._update = afresh._learn = lambda *args: False
    shared: dict = {}
    for t, cells in enumerate((old, new)):
        for team_map in (m, afresh):
            team_map.add_tile("r1", Tile(0, 0, cells), float(t), shared)
    assert (m.view.tile(0, 0).cells == afresh.view.tile(0, 0).cells).all()
    assert (m.view.tile(0, 0).cells == new).all()


def test_a_track_chunk_heard_in_another_version_gives_each_board_its_own_new_cells():
    team = boards()
    walked: dict[str, list] = {r: [] for r in TEAM}
    for r, b in team.items():
        b.on_walked = lambda robot, cells, r=r: walked[r].append(list(cells))  # type: ignore[method-assign]
    sender = team["r1"]
    first = sender.blackboard.publication()
    team["r2"].blackboard.adopt(first, checked=True)
    sender.set_pose(0, 1, Heading.NORTH)
    sender.set_pose(0, 2, Heading.NORTH)
    second = sender.blackboard.publication(first.top)
    for r in ("r2", "r3"):  # r3 is not at the first publication's base: it merges
        team[r].blackboard.adopt(second, checked=True)
    assert walked["r2"] == [[(0, 0)], [(0, 1), (0, 2)]]
    assert walked["r3"] == [[(0, 0), (0, 1), (0, 2)]]
    assert team["r2"].team_walked == team["r3"].team_walked == {(0, 0), (0, 1), (0, 2)}


def test_a_memo_is_no_part_of_an_entry_and_own_listeners_hear_only_own_writes():
    e = Entry("pose", [1, 2, 0], "r1", 1, 1.0)
    e.shared()["pose"] = (1, 2, Heading.NORTH)
    assert e == Entry("pose", [1, 2, 0], "r1", 1, 1.0) and "memo" not in repr(e)
    r1, r2 = Blackboard("r1"), Blackboard("r2")
    own, every = [], []
    r2.subscribe(lambda e: own.append(e.owner), own=True)
    r2.subscribe(lambda e: every.append(e.owner))
    r1.put("a", 1)
    r2.put("b", 2)
    r2.adopt(r1.publication(), checked=True)
    r2.merge([Entry("c", 3, "r3", 1, 1.0)])
    assert own == ["r2"] and every == ["r2", "r1", "r3"]
