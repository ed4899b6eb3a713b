"""The mapping team in simulation: coverage, accuracy, halving, overlap and the report."""

import os
from pathlib import Path

import pytest

from collective.arbiter import Proportional
from collective.sim.team import LocalTeam, SimOptions
from collective.sim.world import BUNDLED, load_world
from collective.teammap import MergeRule

MOVINGAI = Path(os.environ["COLLECTIVE_MOVINGAI"])  # found by conftest.py
WORLDS = [*BUNDLED, str(MOVINGAI / "room-32-32-4.map"), str(MOVINGAI / "maze-32-32-4.map")]
_CACHE: dict[str, object] = {}


def world(name: str):
    if name not in _CACHE:
        _CACHE[name] = load_world(name)
    return _CACHE[name]


def mission(name: str, robots: int, noise: str, seed: int = 1, **kw) -> dict:
    team = LocalTeam.build(SimOptions(world(name), robots, seed, noise, max_steps=5000, **kw))
    return team.report(team.run(), 0.0)


@pytest.mark.parametrize("robots", [1, 2, 4])
@pytest.mark.parametrize("name", WORLDS, ids=lambda w: Path(w).stem)
def test_exact_sensors_map_every_world(name, robots):
    r = mission(name, robots, "none")
    assert r["done"] in ("met", "explored"), r
    assert r["coverage"] >= 0.99 and r["accuracy"] >= 0.99, r


@pytest.mark.parametrize("robots", [1, 2, 4])
@pytest.mark.parametrize("name", WORLDS, ids=lambda w: Path(w).stem)
def test_realistic_noise_still_maps_every_world(name, robots):
    r = mission(name, robots, "realistic", seed=robots)
    assert r["done"] in ("met", "explored"), r
    assert r["coverage"] >= 0.97 and r["accuracy"] >= 0.95, r


@pytest.mark.parametrize("name", ["office", "tabletop"])
@pytest.mark.parametrize("noise", ["none", "realistic"])
def test_two_robots_halve_the_work_without_mapping_twice(name, noise):
    one = mission(name, 1, noise)
    two = mission(name, 2, noise)
    # A robot hears its teammate's last tiles a cycle after they were sensed: on the
    # tabletop's few steps that cycle shows.
    assert two["steps"] <= 0.55 * one["steps"] + 1, (one["steps"], two["steps"])
    assert two["overlap"] < 0.15
    # The robots stop following walls once their map is whole, which on these small
    # worlds comes before they meet.
    assert two["done"] in ("met", "explored") and one["done"] == "explored"


@pytest.mark.parametrize("name", ["hall", "nested"])
def test_robots_sent_round_the_perimeter_in_opposite_directions_meet(name):
    two = mission(name, 2, "none")
    assert two["done"] == "met" and two["coverage"] == 1.0, two


def test_eight_robots_share_the_perimeter():
    one, eight = mission("office", 1, "none"), mission("office", 8, "none")
    assert eight["coverage"] >= 0.99 and eight["steps"] < one["steps"] / 4


def test_same_seed_same_run_and_report_shape():
    a, b = mission("nested", 2, "realistic", seed=9), mission("nested", 2, "realistic", seed=9)
    timed = ("ring", "wall_s")  # measured durations: the only things allowed to differ
    assert {k: v for k, v in a.items() if k not in timed} == {k: v for k, v in b.items() if k not in timed}
    assert a["ring"]["rotations"] == b["ring"]["rotations"]
    assert set(a) == {"world", "task", "robots", "seed", "done", "steps", "robot_steps", "t90", "travel_overlap",
                      "straggler", "coverage", "accuracy", "overlap", "ring", "wall_s", "transport", "faults",
                      "survivors"}
    assert a["transport"] == "local" and a["faults"] == [] and a["survivors"] == ["r1", "r2"]
    assert a["steps"] == max(a["robot_steps"]) and len(a["robot_steps"]) == 2
    assert set(a["ring"]) == {"rotations", "hop_ms_p50", "hop_ms_p99"}


def test_max_steps_stops_an_unfinished_mission():
    team = LocalTeam.build(SimOptions(world("office"), 2, 1, "none", max_steps=10))
    r = team.report(team.run(), 0.0)
    assert r["done"] == "max_steps" and r["steps"] == 10 and r["coverage"] < 0.9


def test_the_second_merge_rule_and_arbiter_also_map_the_office():
    r = mission("office", 2, "realistic", task_options={"merge": MergeRule.LATEST_OBSERVATION.value})
    assert r["coverage"] >= 0.97 and r["accuracy"] >= 0.95
    for name in ("tabletop", "office", "hall", "nested"):
        # Under proportional arbitration a robot may not move as its way said (another
        # behavior won a share): it must choose again, not fault (it did, off the tabletop).
        team = LocalTeam.build(SimOptions(world(name), 2, 1, "none", arbiter="proportional"))
        assert isinstance(team.robots[0].cycle.arbiter, Proportional)
        r = team.report(team.run(), 0.0)
        assert r["done"] in ("met", "explored") and not r.get("faulted") and r["coverage"] >= 0.99, (name, r)


def test_the_board_explains_each_decision():
    team = LocalTeam.build(SimOptions(world("tabletop"), 2, 1, "none"))
    team.step()
    bb = team.robots[0].board.blackboard
    assert bb.read("winner") in ("recognition", "mapping")
    assert {"attention/recognition", "attention/mapping"} <= set(bb.section("attention"))
    # and what each robot knows reaches its teammate through the merge
    other = team.robots[1].board.blackboard
    assert other.read("pose", owner="r1") == bb.read("pose")


def test_a_map_the_disk_refuses_after_the_run_is_said_and_counted_against_it(tmp_path):
    """The path is checked before a run, but the disk can still refuse it after: the run
    says why in one line and reports the picture as not written (the command exits 1)."""
    import io

    from collective.sim.run import run_sim

    for png, written in ((tmp_path / "gone" / "map.png", False), (tmp_path / "map.png", True)):
        team = LocalTeam.build(SimOptions(load_world("tabletop"), 1, 1, "none", max_steps=400))
        out, err = io.StringIO(), io.StringIO()
        result, ok = run_sim(team, "tabletop", 1, 400, False, str(png), out, err)
        assert ok is written and png.exists() is written
        assert result["steps"] > 0 and "1 robot" in out.getvalue()  # the summary is there either way
        assert ("could not write the map to" in err.getvalue()) is not written
