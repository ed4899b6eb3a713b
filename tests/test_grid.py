"""The occupancy grid, its tiles, and the team map's merge rules."""

import numpy as np
import pytest

from collective.blackboard import Blackboard, Entry
from collective.grid import EMPTY, FULL, TILE, UNKNOWN, GridBoundsError, OccupancyGrid, Tile, TileError
from collective.teammap import MergeRule, TeamMap, tile_path


def test_grid_grows_in_every_direction_and_keeps_cells():
    g = OccupancyGrid()
    g.set(3, 4, FULL)
    g.set(-40, -2, EMPTY)
    g.set(100, 70, FULL)
    assert (g.get(3, 4), g.get(-40, -2), g.get(100, 70)) == (FULL, EMPTY, FULL)
    assert g.get(50, 50) == UNKNOWN and g.get(-1000, 1000) == UNKNOWN
    ox, oy = g.origin
    assert ox % TILE == 0 and oy % TILE == 0 and ox <= -40 and oy <= -2
    assert g.known_count() == 3


def test_coordinates_beyond_the_bound_are_rejected_clearly():
    g = OccupancyGrid(bound=100)
    with pytest.raises(GridBoundsError, match=r"\(101, 0\) is beyond the grid bound of ±100"):
        g.set(101, 0, FULL)
    with pytest.raises(GridBoundsError):
        g.paint(90, 0, 1, 0, 20, EMPTY)
    with pytest.raises(GridBoundsError):
        g.get(0, -101)


def test_paint_runs_in_all_four_directions_and_reports_change():
    g = OccupancyGrid()
    assert g.paint(5, 5, 1, 0, 3, EMPTY)       # east
    assert g.paint(5, 5, -1, 0, 3, EMPTY)      # west
    assert g.paint(5, 5, 0, 1, 3, FULL)        # south
    assert g.paint(5, 4, 0, -1, 2, FULL)       # north
    assert not g.paint(6, 5, 1, 0, 2, EMPTY)   # nothing new
    assert [g.get(x, 5) for x in range(3, 8)] == [EMPTY, EMPTY, FULL, EMPTY, EMPTY]
    assert [g.get(5, y) for y in range(3, 8)] == [FULL, FULL, FULL, FULL, FULL]


def test_tiles_round_trip_and_dirty_tracking():
    g = OccupancyGrid()
    g.paint(14, 0, 1, 0, 4, FULL)  # crosses from tile (0, 0) into (1, 0)
    assert g.take_dirty() == [(0, 0), (1, 0)]
    assert g.take_dirty() == []
    tile = g.tile(1, 0)
    back = Tile.from_wire(tile.to_wire())
    assert back.tx == 1 and np.array_equal(back.cells, tile.cells)
    other = OccupancyGrid()
    other.load_tile(back)
    assert other.get(16, 0) == FULL and other.get(17, 0) == FULL and other.get(15, 0) == UNKNOWN
    assert {(t.tx, t.ty) for t in g.tiles()} == {(0, 0), (1, 0)}


@pytest.mark.parametrize("change, message", [
    ({"w": 8}, "shape"),
    ({"x": 3}, "aligned"),
    ({"x": 10 ** 6}, "beyond"),
    ({"cells": b"\x00" * 10}, "bytes"),
    ({"cells": b"\x05" * TILE * TILE}, "-1, 0 or 1"),
    ({"y": 1.5}, "integers"),
])
def test_malformed_tiles_are_rejected(change, message):
    wire = OccupancyGrid().tile(0, 0).to_wire() | change
    with pytest.raises(TileError, match=message):
        Tile.from_wire(wire)


def tile_entry(owner: str, seq: int, t: float, cells: dict) -> Entry:
    grid = OccupancyGrid()
    for (x, y), v in cells.items():
        grid.set(x, y, v)
    return Entry(tile_path(0, 0), grid.tile(0, 0).to_wire(), owner, seq, t, "mapping")


def test_master_copy_rule_keeps_own_and_fills_only_unknown_cells():
    tm = TeamMap("r1", ["r1", "r2", "r3"])
    tm.observe(1, 1, 1, 0, 1, False, now=10.0)  # own: (1,1) empty
    assert tm.accept(tile_entry("r2", 1, 20.0, {(1, 1): FULL, (2, 1): FULL}))
    assert tm.accept(tile_entry("r3", 1, 30.0, {(2, 1): EMPTY, (3, 1): EMPTY}))
    assert tm.view.get(1, 1) == EMPTY      # own copy is the master
    assert tm.view.get(2, 1) == FULL       # r2 before r3 in team order
    assert tm.view.get(3, 1) == EMPTY      # only r3 knows it


def test_latest_observation_rule_prefers_the_newest_tile():
    tm = TeamMap("r1", ["r1", "r2", "r3"], MergeRule.LATEST_OBSERVATION)
    tm.observe(1, 1, 1, 0, 1, False, now=10.0)
    assert tm.accept(tile_entry("r2", 1, 20.0, {(1, 1): FULL, (2, 1): FULL}))
    assert tm.accept(tile_entry("r3", 1, 30.0, {(2, 1): EMPTY}))
    assert tm.view.get(1, 1) == FULL       # r2 saw it after we did
    assert tm.view.get(2, 1) == EMPTY      # r3 is newest
    tm.observe(2, 1, 1, 0, 0, True, now=40.0)  # and our newer observation wins again
    assert tm.view.get(2, 1) == FULL


def test_observe_adds_only_information_the_view_lacks():
    tm = TeamMap("r1", ["r1", "r2"])
    tm.accept(tile_entry("r2", 1, 1.0, {(x, 0): EMPTY for x in range(1, 5)}))
    learned = tm.observe(1, 0, 1, 0, 4, True, now=2.0)  # cells 1-4 empty, 5 full
    assert learned == 1
    assert tm.own.get(5, 0) == FULL and tm.own.get(2, 0) == UNKNOWN
    assert tm.observe(4, 0, -1, 0, 3, True, now=3.0) == 1  # westward: 4,3,2 empty, 1 full
    assert tm.view.get(1, 0) == FULL


def test_team_map_rejects_bad_tiles_and_records_why():
    tm = TeamMap("r1", ["r1", "r2"])
    bad = Entry("map/0/0", {"x": 0}, "r2", 1, 0.0)
    misplaced = Entry("map/5/5", OccupancyGrid().tile(0, 0).to_wire(), "r2", 2, 0.0)
    assert not tm.accept(bad) and not tm.accept(misplaced)
    assert "lacks" in tm.rejected[0] and "does not match" in tm.rejected[1]
    assert tm.view.known_count() == 0


def test_publish_puts_changed_tiles_on_the_board():
    bb = Blackboard("r1")
    tm = TeamMap("r1", ["r1"])
    tm.observe(0, 0, 1, 0, 20, True, now=1.0)
    assert tm.publish(bb) == 2
    assert set(bb.section("map")) == {"map/0/0", "map/1/0"}
    assert tm.publish(bb) == 0


@pytest.mark.parametrize("rule", list(MergeRule))
def test_the_view_kept_tile_by_tile_is_the_view_composed_afresh(rule):
    """A teammate's tile updates the view by itself (see TeamMap._update); the view must be
    exactly the one composing the whole tile from every layer each time gives."""
    rng = np.random.default_rng(7)
    team = [f"r{i}" for i in range(1, 7)]
    m, afresh = TeamMap("r3", team, rule), TeamMap("r3", team, rule)
    afresh._update = afresh._learn = lambda *args: False  # always compose the tile from every layer
    latest: dict[tuple[str, int], np.ndarray] = {}
    for step in range(600):
        owner = team[int(rng.integers(len(team)))]
        # A teammate's tile sometimes arrives late; our own observations are made now.
        now = float(step) if owner == "r3" or rng.random() < 0.9 else float(rng.integers(step + 1))
        if owner == "r3":
            x, y, length = int(rng.integers(2 * TILE - 3)), int(rng.integers(TILE)), int(rng.integers(1, 4))
            hit = bool(rng.integers(2))
            for team_map in (m, afresh):
                team_map.observe(x, y, 1, 0, length - int(hit), hit, now)
        else:
            tx = int(rng.integers(2))
            old = latest.get((owner, tx), np.full((TILE, TILE), UNKNOWN, dtype=np.int8))
            # Few changed cells (taken in cell by cell, see TeamMap._learn) or many.
            rate = 0.01 if rng.random() < 0.5 else 0.1
            new = np.where(rng.random((TILE, TILE)) < rate, rng.integers(0, 2, (TILE, TILE)), old).astype(np.int8)
            if rng.random() < 0.05:
                new[rng.random((TILE, TILE)) < 0.5] = UNKNOWN  # a tile that forgets (a buggy peer)
            latest[(owner, tx)] = new
            for team_map in (m, afresh):
                team_map.add_tile(owner, Tile(tx, 0, new), now)
        for t in (0, 1):
            assert (m.view.tile(t, 0).cells == afresh.view.tile(t, 0).cells).all(), (step, t)
    if rule is MergeRule.MASTER_COPY:  # own first, then the team's order: a plain composition
        for t in (0, 1):
            expected = np.full((TILE, TILE), UNKNOWN, dtype=np.int8)
            for r in reversed([r for r in m.order if r in m.layers]):
                cells = m.layers[r].tile(t, 0).cells
                np.copyto(expected, cells, where=cells != UNKNOWN)
            assert (m.view.tile(t, 0).cells == expected).all()
