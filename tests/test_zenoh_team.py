"""One process per robot over Zenoh on loopback, with real faults: SIGKILL, SIGSTOP, restarts."""

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from collective.heading import Heading
from collective.sim.models import NOISE
from collective.sim.service import WorldService
from collective.sim.team import LocalTeam, SimOptions
from collective.sim.world import load_world
from collective.sim.zenoh_team import Fault, FaultError, ZenohTeam, free_endpoint

MOVINGAI = Path(os.environ["COLLECTIVE_MOVINGAI"])  # found by conftest.py


def mission(world: str, robots: int, noise: str = "none", faults: tuple[Fault, ...] = (),
            max_steps: int = 3000) -> tuple[ZenohTeam, dict]:
    team = ZenohTeam(SimOptions(load_world(world), robots, 1, noise, max_steps=max_steps),
                     free_endpoint(), list(faults))
    done = team.run()
    return team, team.report(done, 0.0)


@pytest.mark.parametrize("world, noise", [("office", "none"), ("tabletop", "none"), ("office", "realistic"),
                                          (str(MOVINGAI / "room-32-32-4.map"), "realistic")],
                         ids=["office-exact", "tabletop-exact", "office-realistic", "room-realistic"])
def test_two_robot_processes_map_as_well_as_one_process(world, noise):
    # Without noise the map is exact, as in one process: on the small tabletop the robots
    # often echo off each other before the other's pose arrives, and the walk that
    # corrects it must reach the final boards even from a robot that has finished.
    team, r = mission(world, 2, noise)
    assert r["done"] in ("met", "explored"), r
    floor = (1.0, 1.0) if noise == "none" else (0.97, 0.95)
    assert r["coverage"] >= floor[0] and r["accuracy"] >= floor[1], r
    # The ring turned while they mapped (how often depends on the machine: the tabletop's
    # mission is short, and a slow machine's robots run more cycles between turns).
    assert r["transport"] == "zenoh" and r["ring"]["rotations"] > 0 and r["ring"]["hop_ms_p50"] > 0
    assert team.rejected == 0


def test_the_world_keeps_the_run_timeline_as_one_process_does():
    local = LocalTeam.build(SimOptions(load_world("office"), 2, 1, "none"))
    there = local.report(local.run(), 0.0)
    team, r = mission("office", 2)
    assert r["done"] in ("met", "explored"), r
    assert 0 < r["t90"] <= r["steps"] and 0.0 <= r["travel_overlap"] <= 1.0 and 0.0 <= r["straggler"] <= 1.0, r
    # every cycle of every body went on the timeline once, and the map tiles it heard
    # add up to the coverage the final boards give
    assert team.timeline.robot_steps == sum(r["robot_steps"]) and team.timeline.team_steps == r["steps"]
    assert abs(team.timeline.coverage - r["coverage"]) < 0.01
    # Process timing moves who stops when (one robot may stop at half the run and leave
    # the rest to its teammate: twice the steps), so against the run in one process: 90%
    # no sooner, and as little travel done twice ...
    assert 0.9 * there["t90"] <= r["t90"], (r, there)
    assert abs(r["travel_overlap"] - there["travel_overlap"]) <= 0.05, (r, there)
    # ... and in one process, where robots step in turn, the straggler figure follows the
    # robots' own steps (less the last cycles a robot may hold still, waiting to hear its
    # teammate). Robot processes cycle at their own paces, so there a robot with fewer
    # cycles may have moved to the end: moves count on the team's clock (the test of a
    # slower robot below), and its own steps bound nothing.
    spread = (max(there["robot_steps"]) - min(there["robot_steps"])) / there["steps"]
    assert there["straggler"] >= spread - 0.1, there
    # The world puts the bodies' poses on the timeline, where one process puts the boards':
    # they are the same (a body reports its moves), as the final boards show.
    for name in team.names:
        x, y, heading = team.world.pose(name)
        assert list(team.final.value(name, "pose")) == [x, y, int(heading)]


def test_steps_x_n_against_a_given_one_robot_run():
    team = ZenohTeam(SimOptions(load_world("tabletop"), 2, 1, "none", solo_steps=40), free_endpoint())
    r = team.report(team.run(), 0.0)
    assert r["steps_x_n"] == round(r["steps"] * 2 / 40, 4) and list(r).index("steps_x_n") < list(r).index("coverage")


@pytest.mark.parametrize("when", ["holding", "idle"])
def test_killing_a_robot_loses_nothing_and_the_survivor_finishes(when):
    team, r = mission("office", 2, faults=(Fault("kill", "r2", 25, when),))
    assert r["done"] in ("met", "explored") and r["survivors"] == ["r1"], r
    assert r["faults"][0]["robot"] == "r2" and r["faults"][0]["fault"] == "kill"
    # The dead robot's body stays where it died: in a doorway it walls a room off (1 run in
    # 12 on a loaded machine), so what the survivor can still reach is what must be mapped.
    assert r["coverage_live"] >= 0.99 and r["accuracy"] >= 0.99, r
    assert r["lost_entries"] == 0 and team.audited, team.lost()
    # What r2 published before it died (the world heard it) is still held by the survivor,
    # and nothing of its map appears after its death: each version held was heard, or was
    # held by r1 just after the kill (r1 may have had it from r2's board, by a query, before
    # r2 published it). (When r2 starts ahead of r1 it may cycle past step 25 before its
    # first turn, and die having published nothing: then nothing of it may be held either.)
    heard = {e.path: e.seq for e in team.heard("r2", "map/")}
    held = {e.path: e.seq for e in team.final.own("r2", "map/")}
    at_kill = {p: s for (o, p), s in team.audited["r1"].items() if o == "r2" and p.startswith("map/")}
    assert all(held.get(p, 0) >= s for p, s in heard.items()), (heard, held)
    assert all(s <= max(heard.get(p, 0), at_kill.get(p, 0)) for p, s in held.items()), (heard, held, at_kill)


def test_a_hung_robot_is_skipped_and_the_others_finish():
    team, r = mission("office", 3, faults=(Fault("stop", "r2", 20, "holding"), Fault("stop", "r2", 21),
                                           Fault("kill", "r1", 100000)))
    assert r["done"] in ("met", "explored") and "r2" not in r["survivors"], r
    assert r["coverage_live"] >= 0.99 and r["lost_entries"] == 0
    # what was asked for and could not be done is reported, with why (which of the two
    # stops comes first, the token at step 20 or step 21, is the machine's timing)
    stopped = r["faults"][0]
    other = "stop r2@21" if stopped["when"] == "holding" else "stop r2@20:holding"
    assert sorted(r["faults_not_done"]) == ["kill r1@100000 (the mission ended first)",
                                            f"{other} (r2 was stopped at its step {stopped['step']} first)"], r


def test_a_hung_robot_restarted_is_back_in_the_team_and_a_killed_one_stays_dead():
    # r2 hangs at its step 10 and is restarted once it is seen hung (its steps no longer
    # move, so no step of its own can say when); r4 is killed, and neither its restart,
    # due at the same step, nor its stop, due long after by r1's steps, happens.
    team = ZenohTeam(SimOptions(load_world("office"), 4, 1, "none", max_steps=3000), free_endpoint(),
                     [Fault("stop", "r2", 10), Fault("kill", "r4", 15), Fault("restart", "r4", 15),
                      Fault("stop", "r4", 80, "holds=r1")])
    ended: list[str] = []
    runner = threading.Thread(target=lambda: ended.append(team.run()))
    runner.start()
    deadline = time.monotonic() + 120
    while "r2" not in team.stopped and runner.is_alive() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "r2" in team.stopped, team.fault_log
    team.inject_now("restart", "r2")
    runner.join(timeout=300)
    assert not runner.is_alive() and ended, "the mission did not end"
    r = team.report(ended[0], 0.0)
    assert r["done"] in ("met", "explored") and r["survivors"] == ["r1", "r2", "r3"], r
    assert "r2" not in r.get("faulted", {}) and r["robot_steps"][1] > 10, r
    assert sorted((f["fault"], f["robot"]) for f in r["faults"]) == [("kill", "r4"), ("restart", "r2"), ("stop", "r2")]
    assert sorted(r["faults_not_done"]) == ["restart r4@15 (r4 was killed at its step 15 first)",
                                            "stop r4@80:holds=r1 (r4 was killed at its step 15 first)"], r


def test_a_restarted_robot_recovers_its_state_and_rejoins_the_ring():
    # A map r1 cannot finish alone while r2's process starts again (on the office it
    # sometimes had: r2 then came back to a whole map, and had nothing left to do).
    # Restarted once it has handed the token on, so it has a state to recover: at its
    # step 30 alone, on a loaded machine, r2 had sometimes had no turn yet (1 loaded run in 67)
    # and came back to nothing of its own.
    team, r = mission(str(MOVINGAI / "room-32-32-4.map"), 2, faults=(Fault("restart", "r2", 30, "passed"),))
    assert r["survivors"] == ["r1", "r2"] and r["done"] in ("met", "explored"), r
    assert r["coverage"] >= 0.99 and r["lost_entries"] == 0
    # it kept mapping after the restart, and its map layer still holds what it had before
    assert r["robot_steps"][1] > 30
    before = {p for o, p in team.audited_entries() if o == "r2" and p.startswith("map/")}
    after = {e.path for e in team._board.snapshot() if e.owner == "r2" and e.path.startswith("map/")}
    assert before and before <= after


def test_the_rotations_reported_are_the_whole_run_s_not_those_since_a_restart():
    team, r = mission("office", 3, faults=(Fault("restart", "r3", 10),))
    taken = dict(team.ring.taken)  # r3 had no turn while its process started again
    assert taken["r3"] < r["ring"]["rotations"] <= max(taken["r1"], taken["r2"]), (r["ring"], taken)


def test_two_of_four_killed_and_the_other_two_finish():
    team, r = mission("office", 4, faults=(Fault("kill", "r2", 15), Fault("kill", "r3", 20, "holding")))
    assert sorted(r["survivors"]) == ["r1", "r4"] and r["done"] in ("met", "explored"), r
    assert r["coverage_live"] >= 0.99 and r["lost_entries"] == 0


def test_the_lowest_robot_killed_just_as_the_token_is_lost():
    # r2 dies holding the token and r1, whose job it would be to issue a new one, with it.
    team, r = mission("office", 3, faults=(Fault("kill", "r2", 20, "holding"), Fault("kill", "r1", 20, "holds=r2")))
    assert r["survivors"] == ["r3"] and r["done"] in ("met", "explored"), r
    # Two bodies may now block the hallway: what r3 can still reach, it has mapped.
    assert r["coverage_live"] >= 0.99 and r["lost_entries"] == 0


def test_robots_reach_a_world_whose_config_file_says_where_it_listens(tmp_path):
    # No robot config files beside it: the robots connect to the file's endpoint, not
    # to --listen's default (where nobody listens).
    config = tmp_path / "world" / "zenoh.json5"
    config.parent.mkdir()
    config.write_text('{ mode: "router", listen: { endpoints: ["%s"] }, scouting: { multicast: { enabled: false } } }'
                      % free_endpoint())
    team = ZenohTeam(SimOptions(load_world("tabletop"), 2, 1, "none", max_steps=3000), "tcp/127.0.0.1:9",
                     zenoh_config=str(config))
    r = team.report(team.run(), 0.0)
    assert r["done"] in ("met", "explored") and r["coverage"] == 1.0, r


def test_a_team_with_every_robot_killed_ends_with_no_survivors_not_max_steps():
    team, r = mission("tabletop", 2, faults=(Fault("kill", "r1", 1), Fault("kill", "r2", 1)))  # nothing mapped
    assert r["done"] == "no_survivors" and r["survivors"] == [] and r["steps"] < 3000, r
    assert r["robot_steps"] == [0, 0], r  # killed at their step 1: no cycle was done
    assert 0.0 <= r["overlap"] <= 1.0 and r["coverage"] < 1.0, r


def test_fault_specs_are_checked():
    assert Fault.parse("kill", "r2@40:holding", ["r1", "r2"]) == Fault("kill", "r2", 40, "holding")
    assert Fault.parse("stop", "r1@3", ["r1"]).when == "step"
    assert [str(Fault.parse("kill", spec, ["r1", "r2"])) for spec in ("r1@3", "r2@4:holds=r1")] == \
        ["kill r1@3", "kill r2@4:holds=r1"]
    passed = Fault.parse("restart", "r2@30:passed", ["r1", "r2"])
    # due once r2, at step 30 or later, hands the token on; not when it takes it, nor when r1 passes it
    assert passed.due(30, None, "r2") and not passed.due(29, None, "r2")
    assert not passed.due(30, "r2") and not passed.due(30, None, "r1")
    for bad in ("r2", "r2@x", "r9@3", "r2@0", "r2@3:sometimes", "r2@3:holds=r7", "r2@\u0663", "@30"):
        with pytest.raises(FaultError):
            Fault.parse("kill", bad, ["r1", "r2"])
    with pytest.raises(FaultError, match="no robot 'r7' in a team of r1, r2$"):
        Fault.parse("kill", "r2@3:holds=r7", ["r1", "r2"])  # the robot is what is wrong, not the word


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "sigkill"])
def test_a_killed_sim_leaves_no_robot_processes_behind(sig):
    world = str(MOVINGAI / "room-32-32-4.map")
    sim = subprocess.Popen([sys.executable, "-m", "collective", "sim", "--world", world, "--listen", free_endpoint()],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        children: list[int] = []
        deadline = time.monotonic() + 30
        while len(children) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
            found = subprocess.run(["pgrep", "-P", str(sim.pid)], capture_output=True, text=True).stdout
            children = [int(p) for p in found.split()]
        assert len(children) == 2
        sim.send_signal(sig)
        sim.wait(timeout=30)
        deadline = time.monotonic() + 15
        while any(Path(f"/proc/{p}").exists() and "zombie" not in _state(p) for p in children) \
                and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in children if Path(f"/proc/{p}").exists() and "zombie" not in _state(p)]
    finally:
        if sim.poll() is None:
            sim.kill()


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/status").read_text().split("State:")[1].split("\n")[0]
    except (OSError, IndexError):
        return "gone"


def test_a_motion_answered_too_late_is_made_once_and_settled_before_the_next_reading():
    from collective.mapping.actuation import ActuatorManagement
    from collective.mapping.board import MappingBoard, MappingConfig
    from collective.mapping.sensing import SensorManagement
    from collective.body import BodyInterrupted
    from collective.transport.bodies import MOTION_TRIES, BodyRefused, BodyServer, BodyTimeout, RemoteBody
    from collective.transport.config import ZenohSettings
    from collective.transport.keys import TeamKeys
    from collective.transport.link import open_session

    world = load_world("hall")
    service = WorldService(world, world.starts[:1], ["r1"], NOISE["none"], 1)
    physics = service.physics
    timeout = 0.2
    slow_until = {"forward": 0.0, "compass": 0.0, "turn": 0.0}  # replies wait until then (served at once)

    def handle(robot: str, op: str, args: dict) -> object:
        result = service.handle(robot, op, args)
        time.sleep(max(0.0, slow_until.get(op, 0.0) - time.monotonic()))
        return result

    endpoint = free_endpoint()
    with open_session(ZenohSettings(listen=[endpoint])) as server_session, \
            open_session(ZenohSettings(connect=[endpoint])) as robot_session:
        server = BodyServer(server_session, TeamKeys("t"), handle)
        body = RemoteBody(robot_session, TeamKeys("t"), "r1", timeout=timeout)
        assert body.wait_for_world(patience=30).sonar_range_inches == world.sonar_range_inches
        assert body.turn(1).ok  # from west to north, into the open hall
        x, y = physics.cells[0]
        board = MappingBoard(MappingConfig("r1", ["r1"], (x, y, physics.headings[0]), world.cell_inches,
                                           world.sonar_range_inches))
        sensing, actuators = SensorManagement(body), ActuatorManagement(body)
        sensing.run(board)
        # Every try of this forward goes unanswered in time; the world made it on the first.
        slow_until["forward"] = time.monotonic() + MOTION_TRIES * timeout + 0.5
        board.blackboard.put("motion", "forward", "test")
        with pytest.raises(BodyTimeout):
            actuators.run(board)
        moved = physics.cells[0]
        assert moved != (x, y) and board.pose[:2] == (x, y)  # the body moved, the pose does not know
        time.sleep(max(0.0, slow_until["forward"] - time.monotonic()) + 0.1)
        actuators.settle(board)  # the next cycle, before it reads: asked again under its id
        assert board.pose[:2] == moved == physics.cells[0]  # made once, and now believed
        assert body.settle() is None and actuators.unsettled is None
        sensing.run(board)
        board.blackboard.put("motion", "forward", "test")
        actuators.run(board)  # a new motion, a new id: a new move
        assert physics.cells[0] != moved and board.pose[:2] == physics.cells[0]
        # A turn answered, and the compass after it not: the heading is settled by the compass.
        sensing.run(board)
        slow_until["compass"] = time.monotonic() + timeout + 0.5
        board.blackboard.put("motion", "right", "test")
        with pytest.raises(BodyTimeout):
            actuators.run(board)
        assert physics.headings[0] is Heading.EAST and board.pose[2] is Heading.NORTH
        time.sleep(max(0.0, slow_until["compass"] - time.monotonic()) + 0.1)
        actuators.settle(board)
        assert board.pose[2] is Heading.EAST and actuators.unsettled is None
        # A motion the world never heard of (it was gone) is made when it is settled.
        server.close()
        with pytest.raises(BodyTimeout):
            body.turn(1)
        server = BodyServer(server_session, TeamKeys("t"), handle)
        deadline = time.monotonic() + 30
        while True:  # the queryable reaches the robot's session a moment after it is declared
            try:
                settled = body.settle()
                break
            except BodyTimeout:
                assert time.monotonic() < deadline
        assert settled is not None and settled.ok and physics.headings[0] is Heading.SOUTH
        with pytest.raises(BodyRefused):
            body.forward("sideways")  # answered, with a refusal: not made, so nothing to settle
        assert body.settle() is None and physics.headings[0] is Heading.SOUTH
        # The world's word on the pose settles a turn unanswered until then: a robot takes
        # that pose (after a failed cycle), and the turn is not asked for again, so a world
        # started since does not make it from there.
        slow_until["turn"] = time.monotonic() + MOTION_TRIES * timeout + 0.5
        with pytest.raises(BodyTimeout):
            body.turn(1)
        time.sleep(max(0.0, slow_until["turn"] - time.monotonic()) + 0.1)
        assert body.pose()[2] is Heading.WEST is physics.headings[0]
        assert body.settle() is None and physics.headings[0] is Heading.WEST
        body.interrupt()  # the robot is stopping: what is cut short is no body failure to count
        with pytest.raises(BodyInterrupted, match="the robot is stopping"):
            body.turn(1)
        server.close()


def test_a_robot_the_world_does_not_serve_is_told_why_and_the_world_says_it_once(caplog):
    from collective.transport.bodies import BodyRefused, BodyServer, RemoteBody
    from collective.transport.config import ZenohSettings
    from collective.transport.keys import TeamKeys
    from collective.transport.link import open_session

    world = load_world("office")
    service = WorldService(world, world.starts[:1], ["r1"], NOISE["none"], 1)  # serves r1 only
    endpoint = free_endpoint()
    caplog.set_level(logging.INFO, logger="collective.transport.bodies")
    with open_session(ZenohSettings(listen=[endpoint])) as server_session, \
            open_session(ZenohSettings(connect=[endpoint])) as robot_session:
        BodyServer(server_session, TeamKeys("t"), service.handle)
        body = RemoteBody(robot_session, TeamKeys("t"), "r2", timeout=0.5)
        with pytest.raises(BodyRefused, match="world refused spec: no simulated body 'r2'$"):
            body.wait_for_world(patience=3)
    said = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert sum("is r2 among the robots that world serves?" in m for m in said) == 1, said
    assert sum(m.startswith("world rejected collective/t/r2/body/spec") for m in said) == 1, said
    assert not any("waiting for a world to serve" in m for m in said), said  # a world is there


def test_a_robot_slower_than_its_teammates_is_no_straggler_while_it_keeps_moving():
    """Robots in their own processes cycle at their own pace: one that gets half the
    processor makes half the cycles, moving to the end. The timeline counts its moves on
    the team's clock (its fastest robot's cycles), so it is no straggler (counted by its
    own cycles it would stop at 5 of 10: half the mission); a robot that stops moving
    early is still caught."""
    def mission(slow_stops_at: int | None) -> dict[str, object]:
        team = ZenohTeam(SimOptions(load_world("office"), 2, 1, "none"), free_endpoint())
        team.world = WorldService(load_world("office"), team.starts, team.names, NOISE["none"], 1, team._on_cycle)
        for k in range(10):
            robots = ["r1"] + (["r2"] if k % 2 else [])  # r2 gets a cycle every other step
            for robot in robots:
                team.world.handle(robot, "sense", {})
                if robot == "r1" or slow_stops_at is None or k < slow_stops_at:
                    team.world.handle(robot, "turn", {"id": k, "direction": 1})
        team._close_timeline()
        return team.timeline.figures()
    assert mission(None)["straggler"] == 0.0
    # r2's last turn is in its cycle begun at team step 3, over when its next one begins
    # (team step 6): the fast robot moved four steps longer.
    assert mission(4)["straggler"] == 0.4


def test_a_killed_world_s_temporary_folder_is_swept_by_the_next_run(tmp_path):
    from collective.sim.zenoh_team import OWNER_FILE, WORKDIR_PREFIX, sweep_stale_workdirs

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # a pid nobody runs now
    folders = {}
    for name, owner in (("dead", str(gone.pid)), ("alive", str(os.getpid())), ("unsaid", None)):
        folder = folders[name] = tmp_path / f"{WORKDIR_PREFIX}{name}"
        folder.mkdir()
        (folder / "r1.log").write_text("a robot's log\n")
        if owner is not None:
            (folder / OWNER_FILE).write_text(owner)
    assert sweep_stale_workdirs(str(tmp_path)) == [folders["dead"]]
    assert not folders["dead"].exists() and folders["alive"].exists() and folders["unsaid"].exists()
