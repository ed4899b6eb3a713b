"""Sonar readings to cells (board.cpp's map_world) in all four headings."""

import pytest

from collective.body import BodySpec
from collective.grid import EMPTY, FULL, UNKNOWN
from collective.heading import SIDES, Heading, step
from collective.mapping import MappingBoard, MappingConfig
from collective.mapping.mapper import MapBuilder
from collective.mapping.rays import Ray, SonarMargin, sonar_ray


def test_reading_to_cells_follows_board_cpp():
    # An object 0..15 inches away is in the next cell; 16..31 the one after.
    assert sonar_ray(Heading.NORTH, 8, 16, 240) == Ray(Heading.NORTH, 0, True)
    assert sonar_ray(Heading.NORTH, 15, 16, 240) == Ray(Heading.NORTH, 0, True)
    assert sonar_ray(Heading.NORTH, 16, 16, 240) == Ray(Heading.NORTH, 1, True)
    assert sonar_ray(Heading.EAST, 40, 16, 240) == Ray(Heading.EAST, 2, True)
    # No echo: everything the sonar could reach is free, nothing is full.
    assert sonar_ray(Heading.SOUTH, None, 16, 240) == Ray(Heading.SOUTH, 15, False)


@pytest.mark.parametrize("reading, empty, hit", [
    (40, 2, True),    # the middle of the third cell: taken at its word
    (33, 1, False),   # 1 inch past the edge at 32: the third cell or the second
    (46, 2, False),   # 2 inches short of the edge at 48: the third cell or the fourth
    (1, 0, True),     # nothing is nearer than the next cell, so just past 0 still hits it
    (None, 15, False),  # no echo is no edge
    (35, 2, True),    # 3 inches from the edge at 32 or 48 counts ...
    (45, 2, True),
    (34, 1, False),   # ... 2 does not, nor the edge itself
    (32, 1, False),
    (16, 0, False),   # round the first edge: the next cell or the one after, neither marked
    (14, 0, False),
])
def test_a_reading_near_a_cell_edge_leaves_both_cells_either_side_unmarked(reading, empty, hit):
    margin = SonarMargin(inches=3, fraction=0.0)
    assert sonar_ray(Heading.WEST, reading, 16, 240, margin=margin) == Ray(Heading.WEST, empty, hit)


def test_a_reading_from_a_cell_s_middle_always_counts_with_the_default_margin():
    margin = SonarMargin.of(BodySpec())
    for k in range(1, 16):  # a wall k cells away, read from the middle of the robot's cell
        assert sonar_ray(Heading.NORTH, 16 * k - 8, 16, 240, margin=margin) == Ray(Heading.NORTH, k - 1, True)


def test_the_margin_grows_with_range_to_a_third_of_a_cell():
    margin = SonarMargin(inches=3, fraction=0.01)
    # 4 inches past an edge: clear at 36 inches (margin 3.36), not at 196 (margin 4.96).
    assert sonar_ray(Heading.EAST, 36, 16, 240, margin=margin) == Ray(Heading.EAST, 2, True)
    assert sonar_ray(Heading.EAST, 196, 16, 240, margin=margin) == Ray(Heading.EAST, 11, False)
    # However wide the margin, the middle third of a cell counts.
    wide = SonarMargin(inches=50, fraction=0.0)
    assert sonar_ray(Heading.EAST, 40, 16, 240, margin=wide) == Ray(Heading.EAST, 2, True)
    assert sonar_ray(Heading.EAST, 37, 16, 240, margin=wide) == Ray(Heading.EAST, 1, False)


def test_the_map_builder_leaves_an_ambiguous_echo_s_cells_unknown():
    # 226 inches north is 2 inches past the edge at 224: the wall is 14 or 15 cells away.
    board = board_at(Heading.NORTH, {"front": 226, "right": 8, "back": 8, "left": 8})
    MapBuilder.map_cell(board)
    view = board.map.view
    assert all(view.get(10, 10 - k) == EMPTY for k in range(1, 14))
    assert view.get(10, -4) == UNKNOWN and view.get(10, -5) == UNKNOWN
    # A later clear reading of the wall 15 cells away marks it; an ambiguous one leaves it.
    board.blackboard.put("sonar/front", 232)
    MapBuilder.map_cell(board)
    assert view.get(10, -4) == EMPTY and view.get(10, -5) == FULL
    board.blackboard.put("sonar/front", 226)
    MapBuilder.map_cell(board)
    assert view.get(10, -5) == FULL


def test_an_echo_that_may_be_from_the_next_cell_blocks_it():
    board = board_at(Heading.NORTH, {"front": 17, "right": 20, "back": 24, "left": 8})
    assert board.echo_cells("front") == (1, 2) and board.side_state("front") == "blocked"
    assert board.echo_cells("right") == (2, 2) and board.side_state("right") == "free"
    assert board.echo_cells("left") == (1, 1) and board.side_state("left") == "blocked"


def test_ray_cells_and_clipping():
    free, hit = Ray(Heading.WEST, 2, True).cells((5, 5))
    assert free == [(4, 5), (3, 5)] and hit == (2, 5)
    assert Ray(Heading.WEST, 5, True).clipped(3) == Ray(Heading.WEST, 2, False)
    assert Ray(Heading.WEST, 2, True).clipped(9) == Ray(Heading.WEST, 2, True)


def board_at(heading: Heading, readings: dict[str, int | None], team=("r1",), poses=None) -> MappingBoard:
    board = MappingBoard(MappingConfig("r1", list(team), (10, 10, heading)))
    for side in SIDES:
        board.blackboard.put(f"sonar/{side}", readings[side])
    for robot, pose in (poses or {}).items():
        board.team.place(robot, pose)
    return board


@pytest.mark.parametrize("heading", list(Heading))
def test_four_rays_land_in_the_right_cells_for_every_heading(heading):
    readings = {"front": 8, "right": 24, "back": 40, "left": None}
    board = board_at(heading, readings)
    MapBuilder.map_cell(board)
    view = board.map.view
    for side, cells_empty, full in (("front", 0, True), ("right", 1, True), ("back", 2, True), ("left", 15, False)):
        direction = heading.relative(side)
        for k in range(1, cells_empty + 1):
            assert view.get(*step((10, 10), direction, k)) == EMPTY, (side, k)
        beyond = view.get(*step((10, 10), direction, cells_empty + 1))
        assert beyond == (FULL if full else UNKNOWN), side
    assert view.get(10, 10) == EMPTY


def test_a_teammate_on_a_ray_is_not_a_wall():
    # r2 stands two cells ahead: the echo at 24 inches is r2, not a wall.
    board = board_at(Heading.NORTH, {"front": 24, "right": 8, "back": 8, "left": 8},
                     team=("r1", "r2"), poses={"r2": (10, 8, Heading.SOUTH)})
    MapBuilder.map_cell(board)
    assert board.map.view.get(10, 9) == EMPTY
    assert board.map.view.get(10, 8) == UNKNOWN


def test_cells_someone_drove_through_are_never_marked_full():
    board = board_at(Heading.EAST, {"front": 8, "right": 8, "back": 8, "left": 8}, team=("r1", "r2"))
    board.team.stood("r2", (11, 10))
    MapBuilder.map_cell(board)
    assert board.map.view.get(11, 10) == UNKNOWN
    assert board.map.view.get(9, 10) == FULL
