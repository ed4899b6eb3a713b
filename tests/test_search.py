"""The search task: teams find every light target, a misread is never a target, a lost robot's
sightings are taken over, and the board rejects what does not have its shape."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from collective.blackboard import Entry
from collective.tasks import briefed
from collective.heading import Heading
from collective.search.board import SearchBoard
from collective.search.task import TASK
from collective.sim.body import team_bodies
from collective.sim.models import NOISE
from collective.sim.team import LocalTeam, SimOptions
from collective.sim.world import BUNDLED, load_world, parse_world
from collective.task import RobotSetup, TeamView
from team_harness import held

MOVINGAI = Path(os.environ["COLLECTIVE_MOVINGAI"])  # found by conftest.py
WORLDS = [*BUNDLED, str(MOVINGAI / "room-32-32-4.map"), str(MOVINGAI / "maze-32-32-4.map")]
FIGURES = ("targets", "targets_found", "false_targets", "first_found_step", "last_found_step", "searched", "sightings")


def with_targets(name: str, seed: int = 1, k: int = 3):
    world = load_world(name)
    return world if world.targets else world.with_targets(k, seed)


def options(world, robots: int, seed: int = 1, noise: str = "realistic", **task_options) -> SimOptions:
    return SimOptions(world, robots, seed, noise, max_steps=3000, task="search",
                      task_options=briefed(TASK, world, task_options))


def mission(world, robots: int, seed: int = 1, noise: str = "realistic", **task_options) -> dict:
    team = LocalTeam.build(options(world, robots, seed, noise, **task_options))
    return team.report(team.run(), 0.0)


@pytest.mark.parametrize("robots", [1, 2, 4])
@pytest.mark.parametrize("name", WORLDS, ids=lambda w: Path(w).stem)
def test_every_target_is_found_on_every_world_with_realistic_noise(name, robots):
    r = mission(with_targets(name), robots)
    assert r["done"] == "found" and r["targets"] == r["targets_found"] == 3, r
    assert r["false_targets"] == 0 and r["first_found_step"] <= r["last_found_step"] <= r["steps"]
    assert r["steps"] == max(r["robot_steps"]) and len(r["robot_steps"]) == robots
    assert 0 < r["searched"] <= 1


def test_same_seed_same_run_and_the_report_has_the_search_figures():
    world = with_targets("nested", seed=4)
    a, b = mission(world, 2, seed=4), mission(world, 2, seed=4)
    timed = ("ring", "wall_s")
    assert {k: v for k, v in a.items() if k not in timed} == {k: v for k, v in b.items() if k not in timed}
    assert set(FIGURES) <= set(a) and a["task"] == "search"


class Misread:
    """A simulated body whose light sensor on ``side`` reads 255 in the given cycles (a glint
    the noise model did not make: the test puts it exactly where it wants it)."""

    def __init__(self, body, side: str, cycles: set[int]) -> None:
        self.body, self.side, self.cycles, self.cycle = body, side, cycles, 0

    def light(self, side: str) -> int:
        return 255 if side == self.side and self.cycle in self.cycles else self.body.light(side)

    def compass(self) -> float:
        self.cycle += 1  # sensing reads the compass last, once a cycle
        return self.body.compass()

    def __getattr__(self, name):
        return getattr(self.body, name)


def test_a_false_sighting_does_not_end_the_search():
    # One target, far from the start; the team is told there is one. A spike on the left
    # light sensor two cycles running, early, is seen, homed in on and dismissed; only the
    # real target, confirmed, ends the search.
    world = parse_world("##############\n#>...........#\n#...........*#\n##############\n", "strip", "strip.world")
    starts = world.starts
    _, (body,) = team_bodies(world, starts, ["r1"], NOISE["none"], 1)
    spiky = Misread(body, "left", {2, 3})
    team = LocalTeam.build(options(world, 1, noise="none"), bodies=[(spiky, body.spec())])
    done = team.run()
    r = team.report(done, 0.0)
    board = team.robots[0].board
    spiked = [s for s in board.sightings.values() if s.cell[0] <= 3]
    assert spiked and all(s.status == "dismissed" for s in spiked), board.sightings
    assert r["done"] == "found" and r["targets_found"] == 1 and r["false_targets"] == 0, r
    assert r["first_found_step"] > 6 and [f.cell for f in board.found.values()] == [(12, 2)]


def test_realistic_glints_are_dismissed_and_never_counted():
    world = with_targets(str(MOVINGAI / "room-32-32-4.map"), seed=3)
    team = LocalTeam.build(options(world, 1, seed=3))
    r = team.report(team.run(), 0.0)
    board = team.robots[0].board
    dismissed = [s for s in board.sightings.values() if s.status == "dismissed"]
    assert dismissed and r["false_targets"] == 0 and r["targets_found"] == 3, r


def test_reach_counts_a_target_only_once_a_robot_stood_on_it():
    world = with_targets("office", seed=2)
    team = LocalTeam.build(options(world, 2, seed=2, reach=True))
    r = team.report(team.run(), 0.0)
    assert r["done"] == "found" and r["targets_found"] == 3, r
    stood = set().union(*(set(path) for path in team.paths.values()))
    assert set(world.targets) <= stood
    assert all(f.cell in world.targets for robot in team.robots for f in robot.board.found.values())


def test_without_a_briefing_the_team_searches_everything_reachable():
    world = with_targets("nested", seed=2)
    r = mission(world, 2, seed=2, expect=0)
    assert r["done"] == "searched" and r["searched"] >= 0.99 and r["targets_found"] == 3, r


def test_a_lost_teammates_sighting_is_taken_over_and_its_findings_kept():
    world = with_targets("nested", seed=7)
    team = LocalTeam.build(options(world, 2, seed=7))
    r1, r2 = team.robots
    for _ in range(100):
        team.step()
        if r2.board.pursuit is not None and r2.board.found:
            break
    chased = r2.board.pursuit
    assert chased is not None and r2.board.found, "r2 should have found one target and be homing in on another"
    # r2 dies where it stands: its body stays, it takes no more cycles, and r1's process
    # (from r2's liveliness) writes who is alive on r1's board.
    team.robots.remove(r2)
    r1.board.blackboard.put("team/alive", ["r1"], "runtime")
    assert team.run() == "found"
    taken = [s for s in r1.board.sightings.values() if s.of == chased]
    assert taken and taken[0].status == "confirmed", r1.board.sightings
    assert any(max(abs(taken[0].cell[0] - x), abs(taken[0].cell[1] - y)) <= 1 for x, y in world.targets)
    # what r2 found before it died is still on r1's board, and counts
    figures = TASK.figures(TeamView.of(["r1", "r2"], r1.board.blackboard.snapshot(), world, team.starts))
    assert figures["targets_found"] == 3 and {f.cell for f in r2.board.found.values()} <= set(r1.board.target_cells())


def test_teammates_entries_of_the_wrong_shape_are_rejected():
    board = SearchBoard(RobotSetup("r1", ["r1", "r2"], (1, 1, Heading.NORTH)))
    bad = [("sighting/0", [1, 2, 0.5, "maybe", ""]), ("sighting/1", [1, 2, 7, "open", ""]),
           ("found/0", [1, 2]), ("claim", "north"), ("searched/0/0", [1] * 15),
           ("searched/0/0", [1 << 16] + [0] * 15), ("estimate", [1, 2, -1])]
    good = [("sighting/2", [3, 4, 0.9, "open", ""]), ("found/1", [3, 4, 17]), ("claim", [3, 4]),
            ("searched/0/0", [0b101] + [0] * 15), ("estimate", None)]
    result = board.blackboard.merge(Entry(p, v, "r2", i + 1, 0.0) for i, (p, v) in enumerate(bad + good))
    assert len(result.rejected) == len(bad) and len(result.accepted) == len(good)
    assert board.sightings["r2/2"].cell == (3, 4) and board.target_cells() == [(3, 4)]
    assert (0, 0) in board.searched and (2, 0) in board.searched and (1, 0) not in board.searched


def test_the_picture_marks_targets_sightings_and_confirmed_targets():
    world = with_targets("office", seed=1)
    team = LocalTeam.build(options(world, 2))
    team.run()
    drawing = TASK.draw(team.view())
    assert list(drawing.marks) == ["targets", "sightings", "confirmed"]
    assert drawing.marks["targets"] == world.targets and len(drawing.marks["confirmed"]) >= 3
    assert team.picture().marks["confirmed"]  # the runtime's picture carries them


def collective(*args: str) -> subprocess.CompletedProcess:
    script = Path(sys.executable).with_name("collective")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "collective"]
    return subprocess.run([*command, *args], capture_output=True, text=True, timeout=120)


def test_collective_sim_task_search_on_the_command_line(tmp_path):
    png = tmp_path / "search.png"
    run = collective("sim", "--task", "search", "--world", "tabletop", "--targets", "2", "--transport", "local",
                     "--json", "--png", str(png))
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report["task"] == "search" and report["done"] == "found" and report["targets_found"] == 2
    with Image.open(png) as image:
        assert image.format == "PNG"
    flags = collective("sim", "--task", "search", "--help").stdout
    assert "--expect" in flags and "--reach" in flags and "--targets" in flags
    too_many = collective("sim", "--task", "search", "--world", "tabletop", "--targets", "30", "--transport", "local")
    assert too_many.returncode == 2 and too_many.stderr.count("\n") == 1
    assert too_many.stderr.startswith("collective: error: tabletop: has 17 reachable cells")
    world = collective("world", "--world", "tabletop", "--targets", "30", "--listen", "tcp/127.0.0.1:1")
    assert world.returncode == 2 and world.stderr.startswith("collective: error: tabletop: has 17 reachable cells")


def test_search_on_emulated_brainstems_through_real_bytes():
    from collective.drivers.brainstem.bodies import run_brainstem_sim

    r = run_brainstem_sim(options(with_targets("tabletop", k=2), 2))
    assert r["done"] == "found" and r["targets_found"] == 2 and r["false_targets"] == 0, r


@pytest.mark.parametrize("fault, when", [("kill", "step"), ("kill", "holding"), ("stop", "step")],
                         ids=["killed", "killed-holding", "hung"])
def test_over_zenoh_a_lost_robot_loses_nothing_and_the_survivors_find_every_target(fault, when):
    from collective.sim.zenoh_team import Fault, ZenohTeam, free_endpoint

    world = with_targets(str(MOVINGAI / "room-32-32-4.map"))
    team = ZenohTeam(options(world, 3), free_endpoint(), [Fault(fault, "r2", 40, when)])
    r = team.report(team.run(), 0.0)
    assert r["transport"] == "zenoh" and r["survivors"] == ["r1", "r3"] and r["faults"][0]["robot"] == "r2", r
    steps = r["robot_steps"]
    assert 30 <= steps[1] < min(steps[0], steps[2]), steps  # killed midway: the others went on
    assert r["done"] == "found" and r["targets_found"] == 3 and r["false_targets"] == 0, r
    assert r["lost_entries"] == 0, team.lost()
    # what r2 had searched and published before it was lost (the world heard it) is still
    # held by the survivors at the end. (On a loaded machine r2 may be lost having had no
    # turn after its first searched cell: then there is nothing of it to keep.)
    heard = {e.path: e.seq for e in team.heard("r2", "searched/")}
    assert team.final is not None
    kept = {e.path: e.seq for e in team.final.own("r2", "searched/")}
    assert all(kept.get(p, 0) >= s for p, s in heard.items()), (heard, kept)


def test_watch_task_search_shows_sightings_and_confirmed_targets(tmp_path):
    from collective.render import MARK_TEXT
    from collective.sim.zenoh_team import ZenohTeam, free_endpoint

    endpoint = free_endpoint()
    team = ZenohTeam(options(with_targets("office"), 2), endpoint)
    # Held up, and watched once a robot has confirmed a target: a quick search on a loaded
    # machine could otherwise end before the watch has joined, or before it has a target.
    png = tmp_path / "live.png"
    with held(team, lambda: any(team.heard(r, "found/") for r in team.names)):
        watch = subprocess.run([sys.executable, "-m", "collective", "watch", "--task", "search", "--connect", endpoint,
                                "--rate", "2", "--seconds", "8", "--png", str(png)],
                               capture_output=True, text=True, timeout=60)
    assert watch.returncode == 0, watch.stderr
    frame = watch.stdout.split("map written to")[0]  # into a pipe: the state once, at the end
    drawn, _, status = frame.partition("\n\n")
    # Seen from outside, the world is unknown: the marks are sightings, then confirmed targets.
    assert MARK_TEXT[1] in drawn, frame
    assert "rejected: 0" in status, status
    assert png.exists()
