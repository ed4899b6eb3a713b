"""The mapping team's done rule, coordination and run metrics, with the local transport.

Every team finishes (issue 11.1c): the pillar room that used to run to max-steps, and
a property over generated rooms. Claims go on the board and are validated; a dead
robot's claim lapses and survivors stop only when nothing they can reach is unknown.
Travel overlap rises when two robots drive the same corridor.
"""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from collective.blackboard import Entry
from collective.grid import EMPTY
from collective.heading import Heading, step
from collective.mapping import MappingBoard, MappingConfig
import collective.mapping.recognition as recognition
from collective.mapping.coordination import Choice, Claim, read_claim, worth
from collective.mapping.declarations import is_claim
from collective.mapping.frontier import frontier_mask
from collective.sim.generate import pillar_room
from collective.sim.report import Timeline, coverage_live
from collective.sim.team import LocalTeam, SimOptions
from collective.sim.world import parse_world
from collective.task import TeamView
from collective.teambench import bench_world

import numpy as np
import pytest

PILLAR_ROOM = """\
##########
#>....v..#
#<.......#
#....#...#
#........#
##########
"""


def run(world, robots: int, noise: str = "none", seed: int = 1, max_steps: int = 3000) -> dict:
    team = LocalTeam.build(SimOptions(world, robots, seed, noise, max_steps=max_steps))
    return team.report(team.run(), 0.0)


def test_the_pillar_room_finishes_with_two_and_three_robots():
    world = parse_world(PILLAR_ROOM, "pillar", "pillar")
    for robots in (2, 3):
        r = run(world, robots)
        assert r["done"] in ("met", "explored"), r
        assert r["coverage"] == 1.0 and max(r["robot_steps"]) < 100, r


@settings(max_examples=220, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(width=st.integers(2, 12), height=st.integers(2, 9), pillars=st.integers(0, 6),
       robots=st.integers(1, 4), seed=st.integers(0, 10 ** 6))
def test_every_generated_room_finishes_fully_mapped(width, height, pillars, robots, seed):
    world = pillar_room(width, height, pillars, robots, seed)
    # A room of W x H cells is mapped in far fewer cycles than this; a team that loops
    # (circling a pillar, two robots swapping targets) hits it.
    bound = 40 * (width + height) + 100
    r = run(world, len(world.starts), seed=seed, max_steps=bound)
    assert r["done"] != "max_steps", (r["robot_steps"], world.source)
    assert r["coverage"] == 1.0 and r["accuracy"] == 1.0, (r, world.source)


def test_claims_are_validated_and_only_better_claims_discount():
    assert is_claim(None) is None and is_claim([3, -4, 7]) is None
    for bad in ([1, 2], [1, 2, -1], ["1", 2, 3], [1, 2, 3.5], [1 << 30, 0, 1], {"x": 1}):
        assert is_claim(bad) is not None, bad
    assert read_claim("r2", [1, 2]) is None and read_claim("r2", [1, 2, 3]) == Claim("r2", (1, 2), 3)
    board = MappingBoard(MappingConfig("r1", ["r1", "r2"], (1, 1, Heading.NORTH)))
    result = board.blackboard.merge([Entry("claim", [1, 2], "r2", 1, 0.0),
                                     Entry("claim", [5, 5, 4], "r2", 2, 0.0)])
    assert len(result.rejected) == 1 and board.blackboard.read("claim", owner="r2") == [5, 5, 4]
    # What the board's behaviors weigh: the latest valid claim, gone when it says none.
    assert dict(board.stand_claims) == {"r2": Claim("r2", (5, 5), 4)}
    board.blackboard.merge([Entry("claim", None, "r2", 3, 0.0)])
    assert dict(board.stand_claims) == {}
    board.blackboard.merge([Entry("claim", [6, 6, 2], "r2", 4, 0.0)])
    assert dict(board.stand_claims) == {"r2": Claim("r2", (6, 6), 2)}
    board.blackboard.merge([Entry("claim", None, "r2", 5, 0.0, deleted=True)])  # a tombstone
    assert dict(board.stand_claims) == {} and board.blackboard.read("claim", owner="r2") is None
    xs, ys = np.array([5, 9, 20]), np.array([5, 5, 5])
    # r2 reaches its claim in 4 steps: a stand we would reach in 10 is its business ...
    near = worth(xs, ys, np.array([10.0, 10.0, 10.0]), [Claim("r2", (5, 5), 4)], "r1")
    assert near[0] <= 0 and 0 < near[1] < 1 and near[2] == 1
    # ... but one we would reach sooner is ours.
    assert worth(xs, ys, np.array([2.0, 2.0, 2.0]), [Claim("r2", (5, 5), 4)], "r1").tolist() == [1, 1, 1]


def _alive(team: LocalTeam, names: list[str]) -> None:
    """What each live robot's process writes from liveliness: who is alive."""
    for robot in team.robots:
        if robot.name in names:
            robot.board.blackboard.put("team/alive", names, "runtime")


def test_survivors_of_a_killed_robot_stop_only_when_nothing_they_can_reach_is_unknown():
    world = bench_world("rooms:64:7:1")
    for kill_at in (20, 80):
        team = LocalTeam.build(SimOptions(world, 4, 1, "none", max_steps=3000))
        dead = team.robots[1]
        while team.rotations < 3000:
            if team.rotations == kill_at:
                # Killed: it runs no more cycles, its body stays where it is (the sim's
                # physics holds it), and its teammates' liveliness says it is gone, so
                # its claim lapses.
                team.robots.remove(dead)
            _alive(team, [r.name for r in team.robots])
            if not team.step():
                break
        assert all(r.board.finished for r in team.robots), team.rotations
        # The map the survivors hold between them (the dead robot's tiles included).
        held = TeamView.of(["r1", "r2", "r3", "r4"], [e for r in team.robots for e in r.board.blackboard.snapshot()],
                           world, team.starts)
        layers = team.task.layers(held)
        live = coverage_live(world, [r.board.cell for r in team.robots], [dead.board.cell], layers)
        assert live == 1.0, (kill_at, live)
        assert team.task.figures(held)["coverage"] >= 0.99


def test_travel_overlap_rises_when_two_robots_drive_the_same_corridor():
    corridor = parse_world("#########\n#>.....<#\n#########\n", "corridor", "corridor")
    apart = Timeline(corridor, corridor.starts, ["r1", "r2"])
    same = Timeline(corridor, corridor.starts, ["r1", "r2"])
    for at, x in enumerate(range(1, 4), 1):  # r1 drives east, short of the middle
        for timeline in (apart, same):
            timeline.stood("r1", (x, 1, Heading.EAST), at)
        apart.stood("r2", (8 - x, 1, Heading.WEST), at)  # r2 its own half
        same.stood("r2", (x, 1, Heading.EAST), at + 1)  # r2 right behind r1
    assert apart.figures()["travel_overlap"] == 0.0
    assert same.figures()["travel_overlap"] == 0.5
    # And in a whole run: a team mapping the same hall drives over each other's cells.
    r = run(bench_world("rooms:32:7:1"), 4)
    assert 0.0 < r["travel_overlap"] < 0.5 and r["t90"] <= r["steps"]


def test_the_report_has_t90_straggler_and_the_ratio_when_one_robots_steps_are_given():
    world = bench_world("rooms:32:7:1")
    one, two = run(world, 1), run(world, 2)
    assert 0 < one["t90"] <= one["steps"] and one["straggler"] == 0.0
    team = LocalTeam.build(SimOptions(world, 2, 1, "none"))
    done = team.run()
    from collective.sim.report import build_report

    r = build_report(world, 1, team.starts, [x.steps for x in team.robots], done, team.rotations, [], 0.0,
                     "mapping", {}, team.timeline, solo_steps=one["steps"])
    assert r["steps_x_n"] == round(two["steps"] * 2 / one["steps"], 4)
    assert 0.0 <= r["straggler"] <= 1.0


def test_bench_team_prints_the_table_and_plots_the_ratio(tmp_path, capsys):
    from collective.cli import main

    out = tmp_path / "ratio.png"
    assert main(["bench", "team", "--world", "tabletop", "--world", "rooms:32:7:1",
                 "--robots", "1", "--robots", "2", "--png", str(out)]) == 0
    text = capsys.readouterr().out
    rows = [line.split() for line in text.splitlines() if line.startswith(("tabletop", "rooms-32-7-s1"))]
    assert [(r[0], r[1]) for r in rows] == [("tabletop", "1"), ("tabletop", "2"),
                                             ("rooms-32-7-s1", "1"), ("rooms-32-7-s1", "2")]
    assert all(r[4] == "1.00" for r in rows if r[1] == "1") and "mean over 2 worlds,  2 robots" in text
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    assert main(["bench", "team", "--world", "tabletop", "--world", "rooms:32:7"]) == 2  # a clear error,
    said = capsys.readouterr()
    assert said.out == "" and "rooms:32:7" in said.err  # before any run or table
    # A size the world has no room for is left out, and the user is told so.
    assert main(["bench", "team", "--world", "tabletop", "--robots", "1", "--robots", "99"]) == 0
    said = capsys.readouterr()
    assert [line.split()[1] for line in said.out.splitlines() if line.startswith("tabletop")] == ["1"]
    assert "tabletop: no room along its outer wall for 99 robots" in said.err


def test_bench_team_over_seeds_runs_each_seed_and_averages_them(capsys):
    """Each seed places the robots anew: a run and its one-robot yardstick per seed, and
    the mean over every world and seed, with the spread of the per-seed means."""
    from collective.cli import main

    assert main(["bench", "team", "--world", "rooms:32:7:1", "--world", "maze:32:4:1", "--robots", "2",
                 "--seed", "1", "--seed", "2"]) == 0
    text = capsys.readouterr().out
    rows = [line.split() for line in text.splitlines() if line.startswith(("rooms-32-7-s1", "maze-32-4-s1"))]
    assert [(r[0], r[1], r[2]) for r in rows] == [("rooms-32-7-s1", "2", "1"), ("maze-32-4-s1", "2", "1"),
                                                   ("rooms-32-7-s1", "2", "2"), ("maze-32-4-s1", "2", "2")]
    # Seeds place the robots differently, so the missions differ.
    assert [r[3] for r in rows[:2]] != [r[3] for r in rows[2:]]
    ratios = [float(r[4]) for r in rows]
    line = next(line for line in text.splitlines() if line.startswith("mean over 2 worlds x 2 seeds,  2 robots"))
    mean = float(line.split("steps*N ")[1].split()[0])
    assert abs(mean - sum(ratios) / 4) < 0.01
    low, high = sorted([(ratios[0] + ratios[1]) / 2, (ratios[2] + ratios[3]) / 2])
    spread = line.split("per seed steps*N ")[1].split(" to ")
    assert abs(float(spread[0]) - low) < 0.01 and abs(float(spread[1]) - high) < 0.01



def test_a_team_in_a_maze_stops_once_its_map_is_whole():
    """Wall-followers stop when their map has no frontier left, rather than following
    known walls until they meet (16 robots in this maze ran 18 steps on)."""
    team = LocalTeam.build(SimOptions(bench_world("maze:32:4:1"), 16, 1, "none", max_steps=3000))
    whole = None
    while team.step():
        if whole is None and not any(frontier_mask(r.board.map.view)[0].any() for r in team.robots):
            whole = team.rotations  # no robot's map has a frontier left
    assert whole is not None and team.report("explored", 0.0)["coverage"] == 1.0
    assert team.rotations - whole <= 2, (whole, team.rotations)


def _standing_by():
    """Sixteen robots on rooms:64:7:1, run until one stands by: the team, the first robot
    standing by and its object recognition."""
    team = LocalTeam.build(SimOptions(bench_world("rooms:64:7:1"), 16, 1, "none", max_steps=3000))
    recs = {r.name: r.cycle._by_name["recognition"] for r in team.robots}
    while not any(rec.standby for rec in recs.values()):
        assert team.step()
    robot = next(r for r in team.robots if recs[r.name].standby)
    return team, robot, recs[robot.name]


def test_a_robot_standing_by_looks_again_on_the_cycle_after_a_claim_is_given_up(monkeypatch):
    team, robot, rec = _standing_by()
    mate = next(r for r in team.robots if r is not robot and not r.done)
    searches = []  # every search finds nothing to do: the robot stays standing by
    monkeypatch.setattr(recognition, "choose", lambda *a, **k: searches.append(1) or Choice(None, [], standby=True))
    asked = []  # the cells of the claims given up, each time the robot asks whether a stand near them pays

    def claim(steps: int | None) -> None:
        """The teammate goes for another stand (a cell nobody claimed), or gives its claim up."""
        value = None if steps is None else [mate.board.cell[0] + steps, mate.board.cell[1], steps]
        mate.board.blackboard.put("claim", value, "recognition")
        mate.board.publish()
        team._share(mate)
        rec.waits = 2  # not a cycle the robot would look again on anyway

    # The teammate starts with no claim, and the robot has seen that (its claim given up
    # then is none that could pay: no search).
    monkeypatch.setattr(rec, "_may_pay", lambda board, freed: False)
    claim(None)
    rec.attention(robot.board)
    assert not searches and rec.standby
    # A claim made can only lower what stands are worth: nothing to look at again.
    monkeypatch.setattr(rec, "_may_pay", lambda board, freed: asked.append(freed) or True)
    claim(1)
    rec.attention(robot.board)
    assert not searches and not asked
    # It moves to another stand, giving the first up: one that could pay now is searched for.
    claim(2)
    rec.attention(robot.board)
    assert len(searches) == 1 and asked == [[(mate.board.cell[0] + 1, mate.board.cell[1])]]
    # A claim given up that frees nothing that could pay: no search, and the change is
    # noted (not looked at again and again).
    monkeypatch.setattr(rec, "_may_pay", lambda board, freed: False)
    claim(3)
    rec.attention(robot.board)
    rec.attention(robot.board)
    assert len(searches) == 1 and (mate.name, (mate.board.cell[0] + 3, mate.board.cell[1])) in rec._seen_claims


def test_whether_a_claim_given_up_may_pay_looks_only_at_the_stands_near_it():
    _, robot, rec = _standing_by()
    board = robot.board
    xs, ys = rec._planner(board).stands(board.map.view)
    bound, _ = recognition.bound_beyond(xs, ys, board.cell, 0, rec._claims(board))
    payable = [(int(x), int(y)) for x, y, b in zip(xs, ys, bound) if b > -np.inf]
    assert not rec._may_pay(board, [])  # nothing given up: no stand is worth more than it was
    assert rec._may_pay(board, [(int(x), int(y)) for x, y in zip(xs, ys)]) == bool(payable)
    far = (min(xs) - recognition.CLAIM_FAR - 1, min(ys) - recognition.CLAIM_FAR - 1)
    assert not rec._may_pay(board, [far])  # given up where no stand is near
    assert payable and rec._may_pay(board, [payable[0]])  # given up just there


def test_a_robot_standing_by_that_finds_nothing_reachable_searches_once(monkeypatch):
    """A look that finds no stand within reach at all (teammates block every way) is not
    made a second time in the same cycle."""
    _, robot, rec = _standing_by()
    searches = []
    monkeypatch.setattr(recognition, "choose", lambda *a, **k: searches.append(1) or Choice(None, [], standby=False))
    monkeypatch.setattr(rec, "_may_pay", lambda board, freed: True)
    rec._seen_claims = rec._seen_claims | {("r9", (0, 0))}  # a claim was given up: it looks again
    rec.waits = 0  # not a cycle whose wait makes a search of its own (PATIENCE)
    rec.attention(robot.board)
    assert len(searches) == 1 and not rec.standby and rec.target is None


def test_a_robot_moved_off_its_drift_holds_still(monkeypatch):
    """A drift's way that no longer starts next to the robot (it stepped aside for a
    teammate) is dropped, not followed."""
    _, robot, rec = _standing_by()
    board = robot.board
    x, y = board.cell
    far = next(c for c in ((x + 2, y), (x - 2, y), (x, y + 2), (x, y - 2)) if board.map.view.get(*c) == EMPTY)
    monkeypatch.setattr(rec, "_may_pay", lambda board, freed: False)  # no look: the old way stays
    rec.path = [far]
    rec.attention(board)
    assert rec.standby and rec._action == "wait" and rec.path == []


def test_a_robot_standing_by_drifts_along_the_way_its_look_left_then_holds_still(monkeypatch):
    """The drift cells a standby choice carries are driven, and only those."""
    _, robot, rec = _standing_by()
    board = robot.board
    ahead = next(c for side in ("front", "left", "right", "back")
                 if board.side_state(side) == "free" and board.teammate_at(c := step(board.cell, board.heading.relative(side))) is None
                 and board.map.view.get(*c) == EMPTY)
    monkeypatch.setattr(recognition, "choose", lambda *a, **k: Choice(None, [ahead], standby=True))
    monkeypatch.setattr(rec, "_may_pay", lambda board, freed: True)  # it looks again at once
    rec._seen_claims = rec._seen_claims | {("r9", (0, 0))}  # a claim given up
    rec.attention(board)
    assert rec.standby and rec._action in ("forward", "left", "right")
    rec.path = []  # the way driven: hold still
    monkeypatch.setattr(recognition, "choose", lambda *a, **k: Choice(None, [], standby=True))
    rec.attention(board)
    assert rec.standby and rec._action == "wait"


def test_in_a_team_of_sixteen_every_fourth_robot_and_those_in_corridors_start_on_the_perimeter(monkeypatch):
    """Split sixteen ways the outer wall would hold the whole team at the map's edge: a
    quarter of the robots start following it, and so does a robot that starts in a
    corridor (in a maze, following walls is the exploration); the rest head for the
    unknown at once. A team of eight all start on the perimeter, as the thesis's robots did."""
    corridor: dict[str, bool] = {}
    real = recognition.in_corridor

    def recorded(board):
        corridor[board.robot] = real(board)
        return corridor[board.robot]

    monkeypatch.setattr(recognition, "in_corridor", recorded)
    fourth = {"r1", "r5", "r9", "r13"}
    for world in ("rooms:64:7:1", "maze:64:3:1"):
        corridor.clear()
        team = LocalTeam.build(SimOptions(bench_world(world), 16, 1, "none", max_steps=10))
        team.step()
        modes = {r.name: r.board.blackboard.read("mode") for r in team.robots}
        in_corridors = {r for r, yes in corridor.items() if yes}
        assert in_corridors and not in_corridors <= fourth, world  # the rule is at work here
        assert {r for r, m in modes.items() if m == "perimeter"} == fourth | in_corridors
        assert all(m == "explore" for r, m in modes.items() if r not in fourth | in_corridors)
        assert all(r.board.blackboard.read("status") == "mapping" for r in team.robots)
    team = LocalTeam.build(SimOptions(bench_world("rooms:64:7:1"), 8, 1, "none", max_steps=10))
    team.step()
    assert all(r.board.blackboard.read("mode") == "perimeter" for r in team.robots)


def test_a_robot_boxed_in_behind_a_working_teammate_is_not_done_before_the_teammate_moves():
    """r16 starts in a notch of room-32-32-4's top wall whose only way out is the cell r15
    starts on. Over Zenoh the first cycles run at once: cycling before r15 had moved or
    published its map, r16 found nothing it could reach unknown and was done after one
    cycle, for the whole run."""
    import os
    from pathlib import Path

    from collective.sim.world import load_world
    from collective.task import done_reason

    world = load_world(str(Path(os.environ["COLLECTIVE_MOVINGAI"]) / "room-32-32-4.map"))
    team = LocalTeam.build(SimOptions(world, 16, 1, "none", max_steps=300))
    r15, r16 = team.robots[14], team.robots[15]
    assert r16.board.cell == (5, 0) and r15.board.cell == (5, 1)
    r16.cycle.run(r16.board)  # before r15's first cycle
    assert done_reason(team.task, r16.board) is None and r16.board.blackboard.read("mode") != "done"
    for _ in range(10):  # bounded
        team.step()
    assert not r16.done and r16.board.cell != (5, 0)


def test_a_robot_that_began_its_pass_in_a_corridor_ends_it_in_a_room(monkeypatch):
    """A door, or two robots side by side by the outer wall, reads as a corridor; in a
    room the robot it sent along the walls heads for the unknown instead, once its
    sonars have put it in a room for ROOM_CYCLES cycles running. Every fourth robot
    keeps its pass."""
    fourth = {"r1", "r5", "r9", "r13"}

    def modes_after(steps: int) -> dict[str, list[str]]:
        team = LocalTeam.build(SimOptions(bench_world("rooms:64:7:3"), 16, 1, "none", max_steps=100))
        seen: dict[str, list[str]] = {r.name: [] for r in team.robots}
        for _ in range(steps):
            team.step()
            for r in team.robots:
                seen[r.name].append(r.board.blackboard.read("mode"))
        return seen

    ended, cycles = modes_after(20), recognition.ROOM_CYCLES
    monkeypatch.setattr(recognition, "ROOM_CYCLES", 10 ** 6)
    kept = modes_after(20)
    left = {r for r, modes in ended.items() if modes[0] == "perimeter" and "explore" in modes and r not in fourth
            and kept[r] == ["perimeter"] * 20}
    assert left, ended  # without the end, these robots were still following walls
    assert all(ended[r].index("explore") >= cycles - 1 for r in left)
    assert all(ended[r][:8] == kept[r][:8] == ["perimeter"] * 8 for r in fourth)


@pytest.mark.parametrize("readings, room", [
    ({"left": 40, "right": 56, "front": 40, "back": 56}, True),     # 6 cells across both ways
    ({"left": 40, "right": 40, "front": 40, "back": 56}, False),    # 5 across one way
    ({"left": 40, "right": 56, "front": None, "back": 56}, True),   # no wall in range ahead: a hall
    ({"left": 24, "right": 24, "front": None, "back": None}, False),  # 3 across: a corridor
])
def test_a_room_has_walls_at_least_six_cells_apart_or_none_in_range_both_ways(readings, room):
    board = MappingBoard(MappingConfig("r1", ["r1"], (0, 0, Heading.NORTH), bound=100))
    for side, inches in readings.items():
        board.blackboard.put(f"sonar/{side}", inches, "sensing")
    assert recognition.in_room(board) is room


@pytest.mark.parametrize("readings, corridor", [
    ({"left": 24, "right": 24, "front": None, "back": 56}, True),   # 3 cells across, open ahead
    ({"left": 24, "right": 24, "front": 40, "back": 24}, True),     # 3 across, 4 along
    ({"left": 24, "right": 24, "front": 24, "back": 24}, False),    # a 3x3 room is no corridor
    ({"left": 24, "right": 40, "front": None, "back": None}, False),  # 4 across: a hall
    ({"left": None, "right": 8, "front": 24, "back": 8}, True),     # 2 across the other way
    ({"left": None, "right": None, "front": None, "back": None}, False),
])
def test_a_corridor_is_at_most_three_cells_across_and_four_along(readings, corridor):
    board = MappingBoard(MappingConfig("r1", ["r1"], (0, 0, Heading.NORTH), bound=100))
    for side, inches in readings.items():
        board.blackboard.put(f"sonar/{side}", inches, "sensing")
    assert recognition.in_corridor(board) is corridor


def test_the_robots_starting_a_pass_alternate_hands_by_their_place_among_themselves():
    """In a split team the starters are every fourth robot: their places, not their
    team indices (all even), decide the hand when no wall is on one side only."""
    sixteen = [f"r{i}" for i in range(1, 17)]
    places = {r: recognition.perimeter_place(sixteen, r) for r in sixteen}
    assert {r: p for r, p in places.items() if p is not None} == {"r1": 0, "r5": 1, "r9": 2, "r13": 3}
    eight = sixteen[:8]
    assert [recognition.perimeter_place(eight, r) for r in eight] == list(range(8))


def test_a_teammate_that_is_done_is_no_rival_and_a_working_one_is():
    team = LocalTeam.build(SimOptions(bench_world("rooms:32:7:1"), 4, 1, "none", max_steps=100))
    robot, mate = team.robots[0], team.robots[1]
    rec = robot.cycle._by_name["recognition"]
    cells = lambda: {tuple(c) for c in rec._rivals(robot.board).tolist()}
    assert cells() == {r.board.cell for r in team.robots[1:]}
    mate.board.blackboard.put("done", "explored", "runtime")
    mate.board.publish()
    team._share(mate)
    assert cells() == {r.board.cell for r in team.robots[2:]}


def test_a_robot_that_stood_by_says_mapping_again_when_it_goes_for_a_stand():
    """The board's status follows the robot: "standing by" while it waits, "mapping" once
    it drives for a stand again (a monitor read "standing by" for the rest of the run)."""
    team, robot, rec = _standing_by()
    assert robot.board.blackboard.read("status") == "standing by"
    for _ in range(400):
        if rec.target is not None or not team.step():
            break
    assert rec.target is not None, "the robot never went for a stand again"
    assert robot.board.blackboard.read("status") == "mapping"
