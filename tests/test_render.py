"""The text map: a live view shrunk to its terminal keeps what tells most."""

import numpy as np

from collective.grid import EMPTY, FULL, UNKNOWN
from collective.heading import Heading
from collective.render import MapPicture, save_png, to_text


def test_a_map_bigger_than_the_terminal_is_shrunk_by_blocks_keeping_robots_and_walls():
    cells = np.full((60, 100), EMPTY, dtype=np.int8)
    cells[0, :] = FULL
    cells[30:, 50:] = UNKNOWN
    picture = MapPicture(cells, poses={"r1": (99, 59, Heading.EAST)})
    whole = to_text(picture).splitlines()
    assert len(whole) == 60 and len(whole[0]) == 100
    small = to_text(picture, (80, 22)).splitlines()  # 60 lines into 22: blocks of 3
    assert len(small) == 20 and max(map(len, small)) <= 34
    assert set(small[0]) == {"#"}  # a block with a wall in it shows the wall
    assert small[-1].endswith(">")  # the robot is drawn, in the unknown corner's block
    assert small[15][:16] == "." * 16 and small[15][17:].strip() == ""  # free, then unknown
    assert to_text(picture, (100, 60)) == to_text(picture)  # it fits already: unchanged


def test_a_picture_the_disk_refuses_is_one_line_on_stderr_and_the_run_goes_on(tmp_path):
    import io

    picture = MapPicture(np.zeros((2, 3), dtype=np.int8))
    out, err = io.StringIO(), io.StringIO()
    assert not save_png(picture, tmp_path / "gone" / "map.png", out, err)  # its folder went away
    assert not out.getvalue() and err.getvalue().count("\n") == 1
    assert err.getvalue().startswith(f"collective: error: could not write the map to {tmp_path / 'gone' / 'map.png'}")
    assert save_png(picture, tmp_path / "map.png", out, err)
    assert out.getvalue() == f"map written to {tmp_path / 'map.png'}\n"


def test_a_team_of_sixteen_has_a_colour_each_far_from_the_cells_greys():
    from collective.render import COLOURS, ROBOT_COLOURS

    def far(a: tuple[int, ...], b: tuple[int, ...]) -> bool:
        return sum(abs(x - y) for x, y in zip(a, b)) > 60

    team = ROBOT_COLOURS[:16]
    assert len(team) == 16 and len(set(team)) == 16
    # no two robots' tracks, and no track and a cell, look alike
    assert all(far(a, b) for i, a in enumerate(team) for b in team[i + 1:])
    assert all(far(a, c) for a in team for c in COLOURS.values())
