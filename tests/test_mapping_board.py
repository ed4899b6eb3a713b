"""A mapping board refuses malformed teammate entries before they can shadow good ones."""

import math

from collective.blackboard import Entry
from collective.grid import OccupancyGrid
from collective.heading import Heading
from collective.mapping import MappingBoard, MappingConfig


def board() -> MappingBoard:
    return MappingBoard(MappingConfig("r1", ["r1", "r2"], (0, 0, Heading.NORTH), bound=100))


def test_bad_values_are_rejected_and_do_not_block_later_good_ones():
    b = board()
    bad = [Entry("pose", [math.nan, 0, 0], "r2", 900, 1.0),
           Entry("pose", [10 ** 6, 0, 1], "r2", 901, 1.0),
           Entry("track/0", [1, 2, 3], "r2", 902, 1.0),
           Entry("map/0/0", {"x": 0, "y": 0, "w": 16, "h": 16, "cells": b"\x07" * 256}, "r2", 903, 1.0),
           Entry("map/99/99", OccupancyGrid().tile(99, 99).to_wire(), "r2", 904, 1.0)]
    result = b.blackboard.merge(bad)
    assert len(result.rejected) == len(bad) and not result.accepted
    good = b.blackboard.merge([Entry("pose", [3, 4, 1], "r2", 5, 2.0)])
    assert good.accepted and b.poses["r2"] == (3, 4, Heading.EAST)


def test_a_teammates_track_clears_cells_we_wrongly_thought_full():
    b = board()
    b.map.observe(2, 0, 1, 0, 0, True, now=1.0)  # we saw "a wall" at (2, 0): it was r2
    assert b.map.view.get(2, 0) == 1
    b.blackboard.merge([Entry("track/0", [2, 0, 3, 0], "r2", 1, 2.0)])
    assert b.map.view.get(2, 0) == 0 and (2, 0) in b.team_walked


def test_publishing_carries_the_correction_a_teammates_track_makes_without_a_look_at_the_view():
    # Over Zenoh a teammate's pose can arrive after our sonar echoed off it, and a robot
    # that has finished no longer looks at its view: its publication must still free the cell.
    b = board()
    b.map.observe(2, 0, 1, 0, 0, True, now=1.0)  # "a wall" at (2, 0): it was r2
    b.publish()
    b.blackboard.merge([Entry("track/0", [2, 0, 3, 0], "r2", 1, 2.0)])
    assert b.publish() == 1
    tile = b.blackboard.read("map/0/0")
    assert tile["cells"][2] == 0  # (2, 0): row 0, column 2, free now


def test_a_growing_track_chunk_adds_only_its_new_cells_and_a_rewritten_one_counts_whole():
    b = board()
    b.blackboard.merge([Entry("track/0", [2, 0, 3, 0], "r2", 1, 2.0)])
    b.blackboard.merge([Entry("track/0", [2, 0, 3, 0, 4, 0], "r2", 2, 3.0)])
    b.blackboard.merge([Entry("track/0", [7, 7], "r2", 3, 4.0)])  # not a longer version: taken whole
    assert b.team.walks.items == [("r2", (2, 0)), ("r2", (3, 0)), ("r2", (4, 0)), ("r2", (7, 7))]
    assert all(c in b.team_walked for c in [(2, 0), (3, 0), (4, 0), (7, 7)]) and (5, 5) not in b.team_walked


def test_a_map_path_that_names_no_tile_is_refused():
    b = board()
    tile = OccupancyGrid().tile(0, 0).to_wire()
    result = b.blackboard.merge([Entry("map/a/b", tile, "r2", 1, 1.0)])
    assert not result.accepted and "not a tile" in result.rejected[0][1]


class _Hearing(MappingBoard):
    """A board built on the mapping one that derives knowledge from more than tiles."""

    def on_entry(self, e: Entry) -> None:
        self.heard.append(e.path)
        super().on_entry(e)


def test_a_board_that_overrides_on_entry_hears_every_entry_unless_it_says_which():
    b = _Hearing(MappingConfig("r1", ["r1", "r2"], (0, 0, Heading.NORTH), bound=100))
    b.heard = []
    tile = OccupancyGrid().tile(0, 0).to_wire()
    b.blackboard.merge([Entry("mode", "explore", "r2", 1, 1.0), Entry("map/0/0", tile, "r2", 2, 1.0)])
    assert b.heard == ["mode", "map/0/0"]
    plain = board()  # the mapping board's tiles and claims, like the runtime's poses and tracks, go to its team copy
    assert plain._task_paths == () and plain.team.paths == ("pose", "track/", "map/", "claim")
