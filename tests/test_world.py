"""World files, MovingAI maps, start placement and ground truth."""

import os
from pathlib import Path

import numpy as np
import pytest

from collective.heading import Heading
from collective.sim.world import BUNDLED, WorldError, load_world, outer_wall_walk, parse_movingai, parse_world

MOVINGAI = Path(os.environ["COLLECTIVE_MOVINGAI"])  # found by conftest.py


def test_world_format_rows_markers_and_settings():
    w = parse_world("; a comment: not a setting\n; cell_inches: 12\n; sonar_range_ft: 6\n"
                    "#####\n#^.v#\n#.#\n", "t", "t.world")
    assert (w.width, w.height, w.cell_inches, w.sonar_range_inches) == (5, 3, 12, 72)
    assert w.starts == [(1, 1, Heading.NORTH), (3, 1, Heading.SOUTH)]
    assert w.is_blocked(3, 2)  # short rows are padded with wall
    assert w.is_blocked(-1, 0) and w.is_blocked(0, 99)  # beyond the grid is blocked


@pytest.mark.parametrize("text, line, message", [
    ("###\n#x#\n###\n", 2, "unexpected character 'x' in column 2"),
    ("; sonar_range_ft: far\n###\n", 1, "needs a number"),
    ("; cell_inches: -4\n###\n", 1, "must be more than 0 and at most 1200, not -4"),
    ("; sonar_margin_inches: -1\n###\n", 1, "must be 0 and at most"),
    ("; sonar_range_ft: nan\n###\n", 1, "sonar_range_ft must be more than 0 and at most 1000, not nan"),
    ("; sonar_range_ft: inf\n###\n", 1, "at most 1000, not inf"),
    ("; sonar_range_ft: 1e300\n###\n", 1, "at most 1000"),
    ("; cell_inches: 1e9\n###\n", 1, "at most 1200"),
])
def test_malformed_world_names_file_and_line(text, line, message):
    with pytest.raises(WorldError, match=message) as err:
        parse_world(text, "bad", "bad.world")
    assert str(err.value).startswith(f"bad.world:{line}: ")


def test_a_world_sets_its_simulated_bodies_sonar_margin():
    """Defaults are a body spec's; 0 turns the margin off; the bodies' spec carries it."""
    from collective.body import BodySpec
    from collective.sim.models import NOISE
    from collective.sim.service import team_bodies

    default = parse_world("#####\n#^.v#\n#####\n", "t", "t.world")
    assert (default.sonar_margin_inches, default.sonar_margin_fraction) == \
        (BodySpec().sonar_margin_inches, BodySpec().sonar_margin_fraction)
    w = parse_world("; sonar_margin_inches: 0\n; sonar_margin_fraction: 0.02\n#####\n#^.v#\n#####\n", "t", "t.world")
    _, bodies = team_bodies(w, w.starts, ["r1", "r2"], NOISE["none"], 1)
    spec = bodies[0].spec()
    assert (spec.sonar_margin_inches, spec.sonar_margin_fraction) == (0.0, 0.02)
    assert BodySpec.from_wire(spec.to_wire()) == spec  # what `collective world` tells its robots
    for bad in ("; sonar_margin_inches: 16", "; sonar_margin_fraction: 1"):
        with pytest.raises(WorldError, match="a sonar margin must be under a cell"):
            parse_world(bad + "\n#####\n#^.v#\n#####\n", "bad", "bad.world")


def test_worlds_too_big_for_a_robots_map_or_that_no_sonar_can_map_are_refused_before_they_are_built():
    with pytest.raises(WorldError, match="bad.world: the sonar's range .* does not reach past the robot's own cell"):
        parse_world("; cell_inches: 300\n#####\n#>.<#\n#####\n", "bad", "bad.world")
    with pytest.raises(WorldError, match="wide.world: is 5000x1 cells: a world must be 1 to 4095 cells each way"):
        parse_world("." * 5000 + "\n", "wide", "wide.world")
    with pytest.raises(WorldError, match="is 3x100000 cells"):  # the header alone: no rows are read
        parse_movingai("type octile\nheight 100000\nwidth 3\nmap\n...\n", "m", "m.map")
    with pytest.raises(WorldError, match="rooms:100000:7:1: is 100000x100000 cells"):
        load_world("rooms:100000:7:1")  # refused at once (built, it would take 10 GB)


def test_empty_and_missing_world_files(tmp_path):
    with pytest.raises(WorldError, match="no rows"):
        parse_world("; only comments\n", "e", "e.world")
    with pytest.raises(WorldError, match="no such world file"):
        load_world(str(tmp_path / "nowhere.world"))
    binary = tmp_path / "junk.world"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(WorldError, match="cannot read"):
        load_world(str(binary))


@pytest.mark.parametrize("text, message", [
    ("type octile\nheight 2\nwidth 3\nmap\n...\n", "has 1 rows"),
    ("type octile\nheight 1\nwidth 3\nmap\n..\n", "wide"),
    ("type octile\nheight x\nwidth 3\nmap\n...\n", "m.map:2: 'height' must be a whole number"),
    ("type octile\nheight 1\nmap\n...\n", "m.map:3: the header has no 'width' line"),
    ("type octile\nheight 1\nwidth 3\n", "no 'map' line"),
    ("type octile\nheight 1\nwidth 3\nmap\n.?.\n", "unexpected character"),
    ("hello world\n", "header line"),
])
def test_malformed_movingai_maps(text, message):
    with pytest.raises(WorldError, match=message):
        parse_movingai(text, "m", "m.map")


def test_bundled_worlds_load_and_have_two_starts_side_by_side():
    for name in BUNDLED:
        w = load_world(name)
        (x1, y1, h1), (x2, y2, h2) = w.starts[:2]
        assert abs(x1 - x2) + abs(y1 - y2) == 1 and h1 == h2.back(), name


def test_placement_spreads_extra_robots_along_the_outer_wall():
    w = load_world("office")
    starts = w.with_robots(6, seed=5)
    cells = [(x, y) for x, y, _ in starts]
    assert len(set(cells)) == 6 and starts[:2] == w.starts
    walk = outer_wall_walk(w)
    assert all(c in walk for c in cells)
    assert w.with_robots(6, seed=5) == starts


def test_movingai_maps_place_robots_deterministically_from_the_seed():
    w = load_world(str(MOVINGAI / "room-32-32-4.map"))
    a, b = w.with_robots(2, seed=1), w.with_robots(2, seed=1)
    assert a == b and a != w.with_robots(2, seed=2)
    (x1, y1, h1), (x2, y2, h2) = a
    assert abs(x1 - x2) + abs(y1 - y2) == 1 and h1 == h2.back()


def test_no_room_to_place_robots_is_a_clear_error():
    w = parse_world("####\n#..#\n####\n", "tiny", "tiny.world")
    assert len(w.with_robots(2, 1)) == 2
    with pytest.raises(WorldError, match="tiny.world: has 0 start cells and no room .* 3 robots"):
        w.with_robots(3, 1)


def test_ground_truth_is_what_the_robots_can_reach():
    w = parse_world("#######\n#^.#..#\n#######\n", "split", "split.world")
    reach = w.reachable()
    assert reach[1, 1] and reach[1, 2] and not reach[1, 4] and not reach[0, 0]


@pytest.mark.parametrize("markers, robots", [(1, 2), (1, 3), (2, 3), (3, 4), (0, 5)])
def test_a_team_always_gets_as_many_robots_as_asked(markers, robots):
    rows = ["##########", "#........#", "#........#", "#........#", "##########"]
    row = list(rows[1])
    for i in range(markers):
        row[1 + 2 * i] = "^"
    rows[1] = "".join(row)
    w = parse_world("\n".join(rows) + "\n", "box", "box.world")
    poses = w.with_robots(robots, seed=3)
    assert len(poses) == robots and len({(x, y) for x, y, _ in poses}) == robots


def test_generated_maps_load_by_their_spec_wherever_a_world_is_asked_for():
    rooms = load_world("rooms:64:7:1")
    assert rooms.blocked.shape == (64, 64) and (rooms.blocked == load_world("rooms:64:7:1").blocked).all()
    assert not (rooms.blocked == load_world("rooms:64:7:2").blocked).all()
    assert load_world("maze:40:3:1").blocked.shape == (40, 40)
    for spec, message in [("rooms:64:x:1", "a generated map is rooms:SIDE:ROOM:SEED: three integers"),
                          ("rooms:64:7", "three integers"), ("rooms:64:0:1", "ROOM must be 1 to 4095, not 0"),
                          ("scatter:32:150:1", "PERCENT must be 0 to 100, not 150"),
                          ("maze:5:7:1", "a 5-cell map has no room for 7-cell corridors"),
                          ("rooms:32:4:-1", "SEED must be 0 or more, not -1")]:
        with pytest.raises(WorldError, match=message):
            load_world(spec)
    with pytest.raises(WorldError, match="no such world file .*; generated maps: rooms:SIDE:SIZE:SEED, maze:"):
        load_world("hallways:64:7:1")


def test_sonar_reach_tables_count_cells_to_the_first_wall():
    from collective.sim.world import _reach_table

    rng = np.random.default_rng(5)
    for _ in range(30):
        blocked = rng.random((int(rng.integers(1, 9)), int(rng.integers(1, 9)))) < 0.3
        h, w = blocked.shape
        for heading in Heading:
            table = _reach_table(blocked, heading)
            for y in range(h):
                for x in range(w):
                    k = 1
                    while 0 <= x + k * heading.dx < w and 0 <= y + k * heading.dy < h \
                            and not blocked[y + k * heading.dy, x + k * heading.dx]:
                        k += 1
                    assert table[y, x] == k, (blocked, heading, x, y)
