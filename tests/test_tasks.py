"""Tasks by name, the runtime freed of any one task, and a task written outside the package.

The rendezvous example (``examples/rendezvous``) is loaded the way a user's task would
be: as ``module:attr`` from a folder on ``PYTHONPATH``, and through its entry point once
installed. Robot processes are real ``collective run`` processes over Zenoh on loopback.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from collective.robot_config import load_robot_config
from collective.sim.team import LocalTeam, SimOptions
from collective.sim.world import load_world
from collective.sim.zenoh_team import Fault, ZenohTeam, free_endpoint
from collective.task import OptionError, resolve_options
from collective.tasks import TaskError, known_tasks, load_task
from team_harness import signalled

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "rendezvous"
RUNTIME = [ROOT / "collective" / p for p in ("robot.py", "member.py", "observer.py", "bodies.py", "cli.py",
                                             "bench.py", "task.py", "taskboard.py", "sim", "tasks.py")]


@pytest.fixture
def example_on_path(monkeypatch):
    """The example importable here and in every robot process this test starts."""
    monkeypatch.syspath_prepend(str(EXAMPLE))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(EXAMPLE), os.environ.get("PYTHONPATH", "")]))


def collective(*args: str, env: dict | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "collective", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, start_new_session=True)


def hall_run(task: str, transport: str, robots: int, *more: str) -> tuple[subprocess.CompletedProcess, dict]:
    """``collective sim`` of ``task`` in the hall without noise, which must succeed, and its report."""
    r = collective("sim", "--task", task, "--transport", transport, "--world", "hall", "--robots", str(robots),
                   "--noise", "none", "--json", *more)
    assert r.returncode == 0, r.stderr[-2000:]
    return r, json.loads(r.stdout.splitlines()[-1])


def test_the_bundled_task_is_found_by_its_entry_point_and_unknown_ones_are_one_line_errors():
    assert "mapping" in known_tasks()
    assert load_task("mapping").name == "mapping"
    with pytest.raises(TaskError, match="known tasks: .*mapping"):
        load_task("patrol")
    with pytest.raises(TaskError, match="cannot import"):
        load_task("no_such_module:TASK")
    # a class that is no task is refused before it is made (an enum cannot even be made bare)
    with pytest.raises(TaskError, match="'collective.heading:Heading' is not a task: it lacks build"):
        load_task("collective.heading:Heading")
    run = collective("sim", "--task", "patrol", "--transport", "local")
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "known tasks" in run.stderr, run.stderr
    run = collective("sim", "--transport", "local", "--noise", "none", "--merge", "sideways")
    assert run.returncode == 2 and "merge" in run.stderr


def test_an_entry_point_or_name_that_leads_nowhere_is_a_one_line_error_that_says_which(tmp_path, monkeypatch):
    info = tmp_path / "broken_tasks-0.dist-info"  # a distribution registering tasks, as pip leaves one
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-tasks\nVersion: 0\n")
    (info / "entry_points.txt").write_text("[collective.tasks]\nbadmod = nomod_xyz:TASK\nbadattr = plain_mod:NOPE\n")
    (tmp_path / "plain_mod.py").write_text("x = 1\n")
    (tmp_path / "needy_mod.py").write_text("import lidar_driver_xyz\nTASK = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    with pytest.raises(TaskError, match=r"task 'badmod' \(entry point 'nomod_xyz:TASK'\): cannot import 'nomod_xyz'"):
        load_task("badmod")
    with pytest.raises(TaskError, match=r"task 'badattr' \(entry point 'plain_mod:NOPE'\): 'plain_mod' has no 'NOPE'"):
        load_task("badattr")
    # a module that is there but lacks what it imports: where, not "known tasks" as for a typo
    with pytest.raises(TaskError) as said:
        load_task("needy_mod:TASK")
    assert "its module failed as it was imported: ModuleNotFoundError: No module named 'lidar_driver_xyz' (" \
        f"{tmp_path / 'needy_mod.py'}:1)" in str(said.value) and "known tasks" not in str(said.value), said.value
    with pytest.raises(TaskError, match="no module named before the ':'"):
        load_task(":TASK")
    with pytest.raises(TaskError, match="no attribute named after the ':'"):
        load_task("plain_mod:")
    # an import the module makes fails on its own: where, whatever kind of ImportError
    (tmp_path / "picky_mod.py").write_text("raise ImportError('needs the lidar extra')\n")
    (tmp_path / "half_mod.py").write_text("from plain_mod import nope\nTASK = 1\n")
    for module, why in (("picky_mod", "ImportError: needs the lidar extra"), ("half_mod", "cannot import name 'nope'")):
        with pytest.raises(TaskError) as said:
            load_task(f"{module}:TASK")
        assert "its module failed as it was imported" in str(said.value) and why in str(said.value), said.value
    run = collective("sim", "--task", "badmod", "--transport", "local")
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "cannot import 'nomod_xyz'" in run.stderr, run.stderr


def test_a_task_module_whose_own_code_fails_on_import_says_where(tmp_path, monkeypatch):
    (tmp_path / "typo_task.py").write_text("import collective\n\nTASK = collective.no_such_thing\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(TaskError) as said:  # not "has no TASK": the module never got that far
        load_task("typo_task:TASK")
    assert "its module failed as it was imported: AttributeError" in str(said.value), said.value
    assert f"({tmp_path / 'typo_task.py'}:3)" in str(said.value), said.value
    (tmp_path / "garbled_task.py").write_text("TASK = 1\ndef (:\n")
    with pytest.raises(TaskError) as said:
        load_task("garbled_task:TASK")
    assert str(said.value).endswith(f"SyntaxError: invalid syntax ({tmp_path / 'garbled_task.py'}:2)"), said.value


def test_an_option_a_task_does_not_declare_is_refused_naming_its_options():
    task = load_task("mapping")
    with pytest.raises(OptionError, match="no option reach .*merge"):
        resolve_options(task.options, {"reach": True}, task.name)
    with pytest.raises(OptionError, match="sideways"):
        resolve_options(task.options, {"merge": "sideways"}, task.name)
    search = load_task("search")
    with pytest.raises(OptionError, match="option expect: -1 is less than 0"):
        resolve_options(search.options, {"expect": -1}, search.name)
    with pytest.raises(OptionError, match="option expect: 'many' is not a whole number"):
        resolve_options(search.options, {"expect": "many"}, search.name)
    assert resolve_options(search.options, {"expect": "3"}, search.name)["expect"] == 3
    run = collective("sim", "--transport", "local", "--mergee", "latest")
    assert run.returncode == 2 and "the mapping task takes --merge" in run.stderr, run.stderr
    run = collective("watch", "--merge", "latest")  # a task's options are its robots', not a watcher's
    assert run.returncode == 2 and "collective watch takes no task options" in run.stderr, run.stderr


def test_an_option_s_own_check_refuses_a_value_naming_why():
    from collective.task import Option

    def waypoints(text: str) -> str | None:
        return None if all(len(p.split(",")) == 2 for p in text.split(";")) else "not x,y;x,y;..."

    option = Option("waypoints", "1,1", "cells to visit", check=waypoints)
    assert option.convert("3,4;5,6") == "3,4;5,6"
    with pytest.raises(OptionError, match="option waypoints: '1,1;x': not x,y;x,y;...$"):
        option.convert("1,1;x")


def test_an_option_of_a_kind_no_command_line_can_give_or_declared_twice_is_refused(task_module):
    from collective.task import Option

    with pytest.raises(TypeError, match=r"option speed: its default \[1, 2\] is a list; an option's default is a bool"):
        Option("speed", [1, 2])
    import enum

    class Level(enum.IntEnum):
        LOW = 1

    assert Option("level", Level.LOW).convert("3") == 3  # a kind's subclass is that kind
    task_module("twice_task", "import rendezvous_task as rt\nfrom collective.task import Option\n\n\n"
                              "class Twice(rt.Rendezvous):\n    options = (Option('mode', 'a'), Option('mode', 'b'))\n\n\n"
                              "TASK = Twice()\n")
    run = collective("sim", "--task", "twice_task:TASK", "--transport", "local")
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "declares option --mode twice" in run.stderr, \
        run.stderr


#: Rendezvous whose build() fails: its option's value cannot be used.
BAD_BUILD_TASK = """
import rendezvous_task as rt


class BadBuild(rt.Rendezvous):
    name = "badbuild"

    def build(self, setup, body, arbiter):
        raise ValueError("not enough values to unpack (expected 2, got 1)")


TASK = BadBuild()
"""


def test_a_build_that_fails_is_one_line_before_any_robot_process_starts(task_module):
    task_module("badbuild_task", BAD_BUILD_TASK)
    for transport in ("local", "zenoh"):  # over Zenoh it had been every robot process ending, exit 1
        run = collective("sim", "--task", "badbuild_task:TASK", "--transport", transport, "--world", "hall",
                         "--noise", "none", timeout=60)
        assert run.returncode == 2 and not run.stdout, (transport, run.stderr[-2000:])
        said = run.stderr.strip().splitlines()
        assert said[-1] == ("collective: error: task badbuild: build() failed for r1: "
                            "ValueError: not enough values to unpack (expected 2, got 1)"), (transport, said[-3:])
        assert run.stderr.count("Traceback") == 1 and "robot r1 ended" not in run.stderr, run.stderr[-2000:]


def test_the_report_s_view_holds_the_task_s_options_defaults_included():
    team = LocalTeam.build(SimOptions(load_world("hall"), 2, 1, "none", task="search", task_options={"expect": 2}))
    assert team.view().options == {"expect": 2, "reach": False}


def test_an_option_value_below_its_minimum_is_refused_before_any_robot_starts():
    for transport in ("local", "zenoh"):  # over Zenoh it had been each robot process ending, exit 1
        run = collective("sim", "--task", "search", "--transport", transport, "--expect", "-1", timeout=60)
        assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
        assert "argument --expect: option expect: -1 is less than 0" in run.stderr and not run.stdout


def test_the_merge_option_offers_exactly_the_merge_rules():
    from collective.teammap import MergeRule

    (merge,) = load_task("mapping").options
    assert merge.choices == tuple(r.value for r in MergeRule) and merge.default == MergeRule.MASTER_COPY.value


def test_naming_a_task_and_asking_for_help_import_no_numpy_or_zenoh():
    # What `--help` costs is mostly imports: numpy and zenoh load only where they are used.
    probe = ("import sys; from collective.cli import main; from collective.tasks import load_task; "
             "load_task('mapping')\n"
             "for argv in ([], ['sim'], ['bench', 'sim'], ['watch'], ['world']):\n"
             "    try: main([*argv, '--help'])\n"
             "    except SystemExit: pass\n"
             "print(sorted(m for m in ('numpy', 'zenoh', 'collective.sim.world') if m in sys.modules))")
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().splitlines()[-1] == "[]", run.stdout[-300:]


def test_no_runtime_module_imports_the_mapping_task():
    # Tasks may build on one another (the search task maps as it goes); the runtime may not.
    tasks = ("collective/mapping/", "collective/search/")
    hits = subprocess.run(["grep", "-rln", "collective.mapping", "collective", "transport", "drivers"],
                          capture_output=True, text=True, cwd=ROOT).stdout.split()
    assert hits and all(h.startswith(tasks) for h in hits), hits


def test_a_task_from_outside_the_package_runs_locally_by_module_and_attr(example_on_path):
    team = LocalTeam.build(SimOptions(load_world("hall"), 3, 1, "none", max_steps=500, task="rendezvous_task:TASK"))
    done = team.run()
    assert done == "met", [r.board.blackboard.read("status") for r in team.robots]
    meet = {tuple(r.board.blackboard.read("meet")) for r in team.robots}
    assert len(meet) == 1
    (mx, my), = meet
    assert all(abs(r.board.cell[0] - mx) + abs(r.board.cell[1] - my) <= 2 for r in team.robots)


def test_a_rendezvous_robot_is_not_met_while_a_teammate_it_hears_alive_has_not_reached_its_board(example_on_path):
    # Over Zenoh a teammate's first entries can come after its liveliness (or never, if it
    # hangs first): the robot alone at its own cell had called the rendezvous met.
    import rendezvous_task as rt
    from collective.heading import Heading
    from collective.task import RobotSetup

    board = rt.RendezvousBoard(RobotSetup("r1", ["r1", "r2"], (3, 3, Heading.NORTH), options={"patience": 10}))
    bb = board.blackboard
    bb.put("meet", [3, 3], "agree")
    bb.put("arrived", True, "wait")
    bb.put("winner", "wait", "arbiter")
    for alive, met in ((["r1", "r2"], None), (["r1"], "met")):
        bb.update("team/alive", alive, "membership")
        assert rt.TASK.done(board) == met, alive


def test_the_rendezvous_counts_as_arrived_only_robots_a_teammate_still_hears(example_on_path):
    # r1 died: its last word (arrived) stays, and so does its last team/alive, written while
    # r2 was stopped; r2 was restarted since and arrived, and r3 hears it.
    import rendezvous_task as rt
    from collective.blackboard import Entry
    from collective.task import TeamView

    said = {"r1": {"arrived": True, "team/alive": ["r1", "r3"]},
            "r2": {"arrived": True, "team/alive": ["r2", "r3"]},
            "r3": {"arrived": True, "team/alive": ["r2", "r3"]}}
    entries = [Entry(path, value, owner, seq, 0.0, "test", False)
               for owner, paths in said.items() for seq, (path, value) in enumerate(paths.items(), 1)]
    assert rt._arrived(TeamView.of(["r1", "r2", "r3"], entries)) == ["r2", "r3"]


def test_rendezvous_over_zenoh_survivors_meet_after_a_robot_is_killed(example_on_path):
    team = ZenohTeam(SimOptions(load_world("hall"), 3, 1, "none", max_steps=800, task="rendezvous_task:TASK"),
                     free_endpoint(), [Fault("kill", "r1", 5, "holds=r3")])  # r3 on its way
    done = team.run()
    r = team.report(done, 0.0)
    assert r["task"] == "rendezvous" and r["faults"] and r["survivors"] == ["r2", "r3"], r
    assert done == "met" and r["arrived"] == 2, r  # not the dead r1, whatever it last said
    poses = {n: tuple(team.final.value(n, "pose")) for n in ("r2", "r3")}
    meets = {tuple(team.final.value(n, "meet")) for n in ("r2", "r3")}
    assert len(meets) == 1, meets
    (mx, my), = meets
    # The first meeting cell was r1's; with r1 dead, the team re-agreed on r2's.
    assert poses["r2"][:2] == (mx, my)
    assert abs(poses["r3"][0] - mx) + abs(poses["r3"][1] - my) <= 1, poses


#: Rendezvous with a bug: on r3, from its 4th cycle, a sensor manager raises (and r3 never
#: finishes: it leaves only by faulting).
BUGGY_TASK = """
import rendezvous_task as rt
from collective.arbiter import Cycle
from collective.task import TaskRobot


class Trip:
    name = "trip"

    def __init__(self, robot):
        self.robot, self.cycles = robot, 0

    def run(self, board):
        self.cycles += 1
        if self.robot == "r3" and self.cycles >= 4:
            raise ValueError("trip wire")


class Buggy(rt.Rendezvous):
    name = "buggy"

    def build(self, setup, body, arbiter):
        robot = super().build(setup, body, arbiter)
        c = robot.cycle
        return TaskRobot(robot.board, Cycle([*c.sensors, Trip(setup.robot)], c.behaviors, c.actuators, c.arbiter))

    def done(self, board):
        # r3 never finishes, or it could stop cycling (and so raising) before its fourth cycle
        return None if board.robot == "r3" else super().done(board)


TASK = Buggy()
"""


@pytest.fixture
def task_module(tmp_path, monkeypatch, example_on_path):
    """Writes a task module a test wants, importable here and in every robot process the
    test starts (the example beside it)."""
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(tmp_path), os.environ["PYTHONPATH"]]))
    return lambda name, text: (tmp_path / f"{name}.py").write_text(text)


@pytest.fixture
def buggy_on_path(task_module):
    task_module("buggy_task", BUGGY_TASK)


#: Rendezvous whose r2 raises in its first cycle only, then goes on.
ONCE_TASK = BUGGY_TASK.replace('if self.robot == "r3" and self.cycles >= 4:', 'if self.robot == "r2" and self.cycles == 1:') \
    .replace('return None if board.robot == "r3" else super().done(board)', 'return super().done(board)')


@pytest.mark.parametrize("transport", ["local", "zenoh"])
def test_a_cycle_that_fails_once_is_said_at_the_end_and_the_robot_goes_on(transport, task_module):
    task_module("once_task", ONCE_TASK)
    r, report = hall_run("once_task:TASK", transport, 2)
    assert report["done"] == "met" and report["survivors"] == ["r1", "r2"] and "faulted" not in report, report
    assert report["failed_cycles"] == {"r2": {"cycles": 1, "latest": "ValueError: trip wire"}}, report
    assert "warning: r2's task failed in 1 cycle and went on: ValueError: trip wire" in r.stderr, r.stderr[-2000:]


def test_a_task_that_raises_takes_its_robot_out_and_the_rest_finish_locally(buggy_on_path):
    r, report = hall_run("buggy_task:TASK", "local", 3)
    assert report["done"] == "met" and report["survivors"] == ["r1", "r2"], report
    assert report["failed_cycles"] == {"r3": {"cycles": 3, "latest": "ValueError: trip wire"}}, report
    assert report["faulted"] == {"r3": "ValueError: trip wire"} and report["robot_steps"][2] == 6, report  # 3 good cycles, 3 failed
    assert "warning: r3 faulted and left the mission: ValueError: trip wire" in r.stderr
    assert r.stderr.count("Traceback") == 1, r.stderr[-2000:]  # said once, with where it came from


def test_a_task_that_raises_over_zenoh_faults_its_robot_and_the_rest_finish(buggy_on_path, tmp_path):
    team = ZenohTeam(SimOptions(load_world("hall"), 3, 1, "none", max_steps=800, task="buggy_task:TASK"),
                     free_endpoint(), workdir=str(tmp_path))
    done = team.run()
    r = team.report(done, 0.0)
    assert done == "met" and r["survivors"] == ["r1", "r2"], r
    assert r["faulted"] == {"r3": "ValueError: trip wire"}, r
    log = (tmp_path / "r3.log").read_text()
    assert log.count("Traceback") == 1, log[-3000:]  # once, not at every retry
    assert "task failure 3 in a row" in log and "task faulted, leaving the ring" in log, log[-3000:]
    # Stopped at the end, each robot says so last, done or not (what a world quotes of a robot that ended).
    for name, state in (("r1", "done"), ("r3", "working")):
        last = (tmp_path / f"{name}.log").read_text().strip().splitlines()[-1]
        assert last.startswith(f"{name}: stopped ({state}) after ") and last.endswith(" s"), last
    assert "r1: done (met) after " in (tmp_path / "r1.log").read_text() and "done (" not in log, log[-3000:]


#: Rendezvous whose schema refuses what its own robots write on ``arrived``.
STRICT_TASK = """
import rendezvous_task as rt
from collective.task import BoardPath, Schema


rt.SCHEMA = Schema(tuple(p if p.pattern != "arrived" else BoardPath("arrived", "never", lambda v: "not today")
                         for p in rt.SCHEMA.paths))  # what its boards check with


class Strict(rt.Rendezvous):
    name = "strict"
    schema = rt.SCHEMA


TASK = Strict()
"""


PICKY_TASK = """
import rendezvous_task as rt


class Picky(rt.RendezvousBoard):
    def check(self, e):  # a board that takes from teammates less than its schema lets it write
        return "not from a teammate" if e.path == "arrived" else super().check(e)


rt.RendezvousBoard = Picky  # what the task's build() makes
TASK = rt.Rendezvous()
"""


def test_a_board_whose_publish_writes_what_its_schema_refuses_faults_its_robot_not_the_run(task_module):
    # The failure is the board's publish, which the team also asks for when the robot leaves.
    task_module("loud_task", "import rendezvous_task as rt\n\n\nclass Loud(rt.RendezvousBoard):\n"
                             "    def publish(self):\n        self.blackboard.put('arrived', 'yes', 'board')\n"
                             "        return 1\n\n\nrt.RendezvousBoard = Loud\nTASK = rt.Rendezvous()\n")
    r = collective("sim", "--task", "loud_task:TASK", "--transport", "local", "--world", "hall", "--robots", "2",
                   "--noise", "none", "--json", "--max-steps", "60")
    assert r.returncode == 1, r.stderr[-2000:]
    report = json.loads(r.stdout.splitlines()[-1])  # the run ended with its report, not a traceback
    assert report["done"] == "no_survivors" and set(report["faulted"]) == {"r1", "r2"}, report
    assert "its board's last publish failed too: EntryError: arrived:" in r.stderr, r.stderr[-2000:]


def test_entries_teammates_refuse_are_counted_and_said_at_the_end(task_module):
    # Over Zenoh a robot says what it refused on its log key (watch shows it); the world's
    # report counts what the world process itself refuses, with the schema.
    task_module("picky_task", PICKY_TASK)
    r, report = hall_run("picky_task:TASK", "local", 2, "--max-steps", "60")
    assert report["rejected"]["count"] > 0 and report["rejected"]["latest"].endswith("not from a teammate"), report
    assert "entries or samples were rejected" in r.stderr and "the task's schema refuses" in r.stderr, r.stderr[-2000:]


@pytest.mark.parametrize("transport", ["local", "zenoh"])
def test_a_put_its_own_schema_refuses_fails_the_cycle_where_it_is_written(transport, task_module):
    # Kept, the value would sit on the writer's board while every teammate drops it.
    task_module("strict_task", STRICT_TASK)
    r = collective("sim", "--task", "strict_task:TASK", "--transport", transport, "--world", "hall", "--robots", "2",
                   "--noise", "none", "--json", "--max-steps", "60")
    assert r.returncode == 1, r.stderr[-2000:]
    report = json.loads(r.stdout.splitlines()[-1])
    assert report["done"] == "no_survivors", report
    assert "EntryError: arrived: not today (every teammate would refuse it)" in r.stderr, r.stderr[-2000:]
    assert "rejected" not in report, report  # nothing refused ever reached a teammate


def test_a_robot_process_that_ends_at_start_says_why_and_the_run_fails(task_module):
    # The task imports in the world process but not in a robot's (a dependency it lacks).
    task_module("fussy_task", "import os\nif os.environ.get('COLLECTIVE_PARENT_PID'):\n"
                              "    raise ImportError('no module named lidar')\nfrom rendezvous_task import TASK\n")
    r = collective("sim", "--task", "fussy_task:TASK", "--world", "hall", "--robots", "2", "--noise", "none",
                   "--json")
    assert r.returncode == 1, r.stderr[-2000:]
    report = json.loads(r.stdout.splitlines()[-1])
    assert report["done"] == "no_survivors" and set(report["exited"]) == {"r1", "r2"}, report
    assert "no module named lidar" in report["exited"]["r1"], report
    assert "robot r1 ended: exit 2" in r.stderr and "sim --logs DIR keeps the robots' logs" in r.stderr, \
        r.stderr[-2000:]


def test_the_arbiter_and_task_options_reach_every_robot_process(tmp_path):
    team = ZenohTeam(SimOptions(load_world("tabletop"), 2, 1, "none", max_steps=400, arbiter="proportional",
                                task_options={"merge": "latest"}), free_endpoint(), workdir=str(tmp_path))
    team.run()
    for name in team.names:
        config = load_robot_config(tmp_path / f"{name}.toml")
        assert config.arbiter == "proportional" and config.task_options == {"merge": "latest"}
        assert "arbiter proportional" in (tmp_path / f"{name}.log").read_text()  # what the process ran


def test_a_second_process_of_a_running_robot_s_id_refuses_to_start(tmp_path):
    import zenoh

    from collective.transport.config import ZenohSettings

    endpoint = free_endpoint()
    # Another process's r1, as the network shows it: its liveliness token is up.
    with zenoh.open(ZenohSettings(listen=[endpoint]).to_config()) as running:
        token = running.liveliness().declare_token("collective/sim/r1/alive")
        config = tmp_path / "r1.toml"
        config.write_text((ROOT / "deploy" / "robots" / "sim-r1.toml").read_text().replace("tcp/127.0.0.1:7447", endpoint))
        run = subprocess.run([sys.executable, "-m", "collective", "run", "--config", str(config)], capture_output=True,
                             text=True, timeout=60, start_new_session=True)
        token.undeclare()
    assert run.returncode == 2, run.stderr[-2000:]
    assert "robot 'r1' of team 'sim' is running already (its liveliness token is held by another process)" \
        in run.stderr, run.stderr[-2000:]


def test_a_robot_whose_world_is_started_again_takes_its_body_s_pose_from_the_new_one(tmp_path):
    endpoint = free_endpoint()

    def world() -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", "collective", "world", "--world", "rooms:128:7:1", "--robots",
                                 "1", "--noise", "none", "--listen", endpoint], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)

    def said(text: str, seconds: float) -> str:
        for _ in range(int(seconds * 10)):  # bounded
            log = (tmp_path / "r1.log").read_text()
            if text in log:
                return log
            time.sleep(0.1)
        return (tmp_path / "r1.log").read_text()

    procs = [world()]
    try:
        toml = (ROOT / "deploy" / "robots" / "sim-r1.toml").read_text()
        config = tmp_path / "r1.toml"
        config.write_text(toml.replace('members = ["r1", "r2"]', 'members = ["r1"]').replace("tcp/127.0.0.1:7447", endpoint))
        with open(tmp_path / "r1.log", "w") as log:
            procs.append(subprocess.Popen([sys.executable, "-m", "collective", "run", "--config", str(config)],
                                          stdout=log, stderr=subprocess.STDOUT, start_new_session=True))
        assert "r1: task mapping" in said("r1: task mapping", 30)
        time.sleep(0.5)  # it has driven off its start cell, and is far from done (some 5,000 steps)
        os.killpg(procs[0].pid, signal.SIGKILL)
        procs[0].wait()
        assert "leaving the ring" in said("leaving the ring", 30)
        procs[0] = world()  # the same world again: every body back at its start
        text = said("the world has the body at", 60)
        assert "the world has the body at" in text and "(a world started again?): taking the body's" in text, text
        assert "rejoining the ring" in said("rejoining the ring", 30)
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()


def test_a_robot_started_by_hand_takes_its_body_from_the_world(tmp_path):
    """`collective world --world hall` says 8 ft sonars; the robot TOML says nothing (or 20 ft)."""
    endpoint = free_endpoint()
    world = subprocess.Popen([sys.executable, "-m", "collective", "world", "--world", "hall", "--robots", "1",
                              "--noise", "none", "--listen", endpoint], stdout=subprocess.PIPE, text=True,
                             start_new_session=True)
    robot = None
    try:
        toml = (ROOT / "deploy" / "robots" / "sim-r1.toml").read_text()
        toml = toml.replace('members = ["r1", "r2"]', 'members = ["r1"]').replace("tcp/127.0.0.1:7447", endpoint)
        toml = toml.replace('kind = "sim"', 'kind = "sim"\nsonar_range_ft = 20')
        config = tmp_path / "r1.toml"
        config.write_text(toml)
        with open(tmp_path / "r1.log", "w") as log:
            robot = subprocess.Popen([sys.executable, "-m", "collective", "-v", "run", "--config", str(config)],
                                     stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
            deadline = time.monotonic() + 30
            text = ""
            while time.monotonic() < deadline and "sonar_range_inches=96" not in text:
                time.sleep(0.2)
                text = (tmp_path / "r1.log").read_text()
        assert "the world says the body is" in text and "sonar_range_inches=96" in text, text
        for p in (robot, world):  # services: asked to stop is how they are meant to end
            os.killpg(p.pid, signal.SIGTERM)
            assert p.wait(timeout=30) == 0
        assert "r1: stopped (" in (tmp_path / "r1.log").read_text()
    finally:
        for p in (robot, world):
            if p is not None and p.poll() is None:
                os.killpg(p.pid, 15)
                p.wait(timeout=10)


def test_a_robot_toml_names_its_task_and_options_and_a_bad_one_is_a_one_line_error(tmp_path):
    base = (ROOT / "deploy" / "robots" / "sim-r1.toml").read_text()
    good = tmp_path / "good.toml"
    good.write_text('arbiter = "proportional"\n' + base + '\n[task]\nname = "mapping"\nmerge = "latest"\n')
    config = load_robot_config(good)
    assert (config.task, config.task_options, config.arbiter) == ("mapping", {"merge": "latest"}, "proportional")
    for extra, message in (('\n[task]\nname = "mapping"\nreach = true\n', "no option reach"),
                           ('\n[task]\nname = "patrol"\n', "no task 'patrol'; known tasks"),
                           ('\n[task]\nmerge = "sideways"\n', "bad.toml: [task] option merge: 'sideways' is not one"),
                           ('\n[task]\nname = "search"\nexpect = -2\n', "bad.toml: [task] option expect: -2 is less")):
        bad = tmp_path / "bad.toml"
        bad.write_text(base + extra)
        run = collective("run", "--config", str(bad), timeout=60)
        assert run.returncode == 2 and run.stderr.count("\n") == 1 and message in run.stderr, run.stderr


#: Rendezvous whose display hooks misbehave: its figures take the report's own keys and
#: one JSON cannot carry, and its drawing's marks are no cells.
SHOWY_TASK = """
from collective.task import Drawing
from rendezvous_task import Rendezvous


class Showy(Rendezvous):
    name = "showy"

    def figures(self, view):
        return {**super().figures(view), "done": "hacked", "steps": -1, "odd": {1, 2}, "nan": float("nan")}

    def draw(self, view):
        return Drawing(marks={"meeting cell": None})


TASK = Showy()
"""


@pytest.mark.parametrize("transport", ["local", "zenoh"])
def test_a_task_whose_figures_and_drawing_are_wrong_still_runs_and_reports(transport, task_module):
    task_module("showy_task", SHOWY_TASK)
    r, report = hall_run("showy_task:TASK", transport, 2)
    assert report["done"] == "met" and report["steps"] > 0 and "odd" not in report and "nan" not in report, report
    assert report["arrived"] == 2 and report["agreed"] is True, report  # the task's good figures stay
    assert r.stderr.count("'done' is the report's own key") == 1, r.stderr[-2000:]
    assert "figure 'odd' cannot go in a JSON report" in r.stderr and "its draw() failed" in r.stderr
    assert "figure 'nan' cannot go in a JSON report" in r.stderr  # NaN is no JSON: a reader would choke


#: Rendezvous whose r2's done() says 42, not a word, from its 3rd cycle on.
NUMBER_DONE_TASK = BUGGY_TASK.replace('raise ValueError("trip wire")', 'pass').replace(
    'return None if board.robot == "r3" else super().done(board)',
    'return 42 if board.robot == "r2" and board.cycles >= 3 else super().done(board)')


@pytest.mark.parametrize("transport", ["local", "zenoh"])
def test_a_done_that_is_no_word_faults_its_robot_and_the_rest_finish(transport, task_module):
    """Every teammate would refuse a ``done`` of 42, and wait for ever for a robot that had
    stopped on it: it is a failure of the task's cycle where it is asked, instead."""
    task_module("number_done_task", NUMBER_DONE_TASK)
    r, report = hall_run("number_done_task:TASK", transport, 3, "--max-steps", "2000")
    assert report["done"] == "met" and report["survivors"] == ["r1", "r3"], report
    assert "TypeError: the task's done() returned 42" in report["faulted"]["r2"], report


#: Rendezvous whose r3, from its 4th cycle, writes a value msgpack cannot carry (a set).
SET_TASK = BUGGY_TASK.replace('raise ValueError("trip wire")', 'board.blackboard.put("command", {1, 2}, "trip")')
#: Rendezvous whose r3, from its 4th cycle, writes a path its schema does not declare.
UNDECLARED_TASK = BUGGY_TASK.replace('raise ValueError("trip wire")', 'board.blackboard.put("debug/where", 1, "trip")')


@pytest.mark.parametrize("transport", ["local", "zenoh"])
def test_a_value_the_network_cannot_carry_is_refused_where_it_is_put(transport, task_module):
    task_module("set_task", SET_TASK)
    _, report = hall_run("set_task:TASK", transport, 3)
    assert report["done"] == "met" and report["survivors"] == ["r1", "r2"], report
    assert report["faulted"]["r3"].startswith("EntryError: command: a board value must be"), report
    assert report["faulted"]["r3"].endswith("can not serialize 'set' object") and "exited" not in report, report


def test_a_path_the_schema_does_not_declare_is_refused_where_it_is_put(task_module):
    # Before, the writer kept it, and only its teammates refused it, counted at the end.
    task_module("undeclared_task", UNDECLARED_TASK)
    _, report = hall_run("undeclared_task:TASK", "local", 3)
    assert report["done"] == "met" and report["survivors"] == ["r1", "r2"] and "rejected" not in report, report
    assert report["faulted"]["r3"] == ("EntryError: debug/where: no path of this task's schema covers it "
                                       "(declare it in the task's schema)"), report


#: Rendezvous whose r2 blocks for ever in its second cycle.
HANG_TASK = """
import time

from rendezvous_task import Rendezvous


class Hang(Rendezvous):
    name = "hang"

    def build(self, setup, body, arbiter):
        robot = super().build(setup, body, arbiter)
        if setup.robot == "r2":
            run, cycles = robot.cycle.run, []

            def stuck(board):
                cycles.append(1)
                if len(cycles) > 1:
                    time.sleep(10 ** 6)
                run(board)

            robot.cycle.run = stuck
        return robot


TASK = Hang()
"""


def test_a_stop_signal_interrupts_a_local_cycle_that_never_returns(task_module):
    from collective.sim.team import STUCK_AFTER

    task_module("hang_task", HANG_TASK)
    code, out, err = signalled(["sim", "--task", "hang_task:TASK", "--transport", "local", "--world", "office",
                                "--noise", "none", "--json"], STUCK_AFTER + 1.5, signal.SIGINT)
    assert code == 130, err[-2000:]
    assert "r2's cycle has run for" in err and "interrupting it" in err, err[-2000:]
    # The run had begun: no word of a team that never started, nor its zero-step report.
    assert "before the team started" not in err and '"steps": 0' not in out, (out[-500:], err[-2000:])


def test_a_robot_that_has_begun_no_cycle_for_long_is_taken_out_and_the_team_ends(task_module, monkeypatch):
    import collective.sim.zenoh_team as zt

    task_module("hang_task", HANG_TASK)
    monkeypatch.setattr(zt, "START_WARN", 1.0)
    monkeypatch.setattr(zt, "STALL_OUT", 3.0)
    # r1 gives up waiting after 50 cycles; r2 never finishes its second: without the world
    # taking it out, the run would wait for it until RUN_TIMEOUT (r1, done, asks again).
    team = ZenohTeam(SimOptions(load_world("office"), 2, 1, "none", max_steps=10 ** 6, task="hang_task:TASK",
                                task_options={"patience": 50}), free_endpoint())
    t0 = time.monotonic()
    done = team.run()
    report = team.report(done, time.monotonic() - t0)
    # r1 gives up, or, once alone, meets at its own cell: either way the team ends
    assert done in ("gave-up", "met") and report["survivors"] == ["r1"], report
    assert report["exited"]["r2"].startswith("stalled: began no cycle for ") and "killed" in report["exited"]["r2"]
    assert report["robot_steps"][1] <= 2 and report["faults"] == [], report


#: Rendezvous whose r2 process hangs while it builds its task, before its first cycle
#: (the world builds every robot's task too, to check it: that build returns).
HANG_AT_START_TASK = """
import os
import time

from collective.robot_config import PARENT_ENV
from rendezvous_task import Rendezvous


class HangAtStart(Rendezvous):
    name = "hang-at-start"

    def build(self, setup, body, arbiter):
        if setup.robot == "r2" and os.environ.get(PARENT_ENV):
            time.sleep(10 ** 6)
        return super().build(setup, body, arbiter)


TASK = HangAtStart()
"""


def test_a_robot_process_that_hangs_before_its_first_cycle_is_taken_out_too(task_module, monkeypatch):
    import collective.sim.zenoh_team as zt

    task_module("hang_start_task", HANG_AT_START_TASK)
    # Room for r1's own start on a slow machine (imports, waiting for r2, recovering): 6 s.
    monkeypatch.setattr(zt, "START_GRACE", 4.0)
    monkeypatch.setattr(zt, "START_WARN", 1.0)
    monkeypatch.setattr(zt, "STALL_OUT", 2.0)
    # r2's liveliness is up, so r1 waits for it (and gives up after 50 cycles); without the
    # stall clock starting with the process, the run would wait for r2 until RUN_TIMEOUT.
    team = ZenohTeam(SimOptions(load_world("office"), 2, 1, "none", max_steps=10 ** 6, task="hang_start_task:TASK",
                                task_options={"patience": 50}), free_endpoint())
    stop, ended = threading.Event(), []
    runner = threading.Thread(target=lambda: ended.append(team.run(stop=stop)))
    runner.start()
    runner.join(90)  # bounded: the world takes r2 out within seconds
    stop.set()
    runner.join(60)
    assert ended and ended[0] in ("gave-up", "met"), ended
    report = team.report(ended[0], 0.0)
    assert report["exited"]["r2"].startswith("stalled: began no cycle for ") and report["robot_steps"][1] == 0, report
    assert report["survivors"] == ["r1"], report


#: The mapping task with every cycle 50 ms long: a run's steps take a known while.
SLOW_TASK = """
import time

from collective.mapping.task import MappingTask


class Slow(MappingTask):
    def build(self, setup, body, arbiter):
        robot = super().build(setup, body, arbiter)
        run = robot.cycle.run

        def slow(board):
            time.sleep(0.05)
            run(board)

        robot.cycle.run = slow
        return robot


TASK = Slow()
"""


def test_a_robot_stopped_for_longer_than_the_stall_limit_and_restarted_is_not_taken_out(task_module, monkeypatch):
    import collective.sim.zenoh_team as zt

    task_module("slow_task", SLOW_TASK)
    monkeypatch.setattr(zt, "START_WARN", 1.0)
    monkeypatch.setattr(zt, "STALL_OUT", 2.0)
    # r2 is stopped at its step 3, and restarted once it has been stopped for longer than
    # the stall limit (r1 and r3 turning the ring meanwhile): its last cycle before the
    # stop is no measure of the new process.
    names = ["r1", "r2", "r3"]
    team = ZenohTeam(SimOptions(load_world("office"), 3, 1, "none", max_steps=10 ** 6, task="slow_task:TASK"),
                     free_endpoint(), [Fault.parse("stop", "r2@3", names)])
    ended: list[str] = []
    runner = threading.Thread(target=lambda: ended.append(team.run()))
    runner.start()
    deadline = time.monotonic() + 120
    while "r2" not in team.stopped and runner.is_alive() and time.monotonic() < deadline:  # bounded
        time.sleep(0.05)
    assert "r2" in team.stopped, team.fault_log
    time.sleep(zt.STALL_OUT + 1.0)
    team.inject_now("restart", "r2")
    runner.join(timeout=300)
    assert not runner.is_alive() and ended, "the mission did not end"
    report = team.report(ended[0], 0.0)
    assert sorted(f["fault"] for f in report["faults"]) == ["restart", "stop"], report
    assert "exited" not in report and report["survivors"] == names and report["robot_steps"][1] > 3, report


def test_the_steps_a_zenoh_run_reports_are_those_it_ended_at_not_after_the_final_collection(task_module):
    # r2 hangs in its cycle holding its board, so asking its queryable at the end takes the
    # query's whole timeout while r1 cycles on.
    task_module("hang_task", HANG_TASK)
    team = ZenohTeam(SimOptions(load_world("office"), 2, 1, "none", max_steps=300, task="hang_task:TASK"),
                     free_endpoint())
    t0 = time.monotonic()
    done = team.run()
    report = team.report(done, time.monotonic() - t0)
    assert done == "max_steps" and 300 <= report["steps"] <= 400 and report["robot_steps"][0] == report["steps"], \
        report


def test_the_world_says_which_robot_has_stopped_cycling_without_being_done(task_module, monkeypatch, caplog):
    import collective.sim.zenoh_team as zt

    task_module("hang_task", HANG_TASK)
    monkeypatch.setattr(zt, "START_WARN", 2.0)
    team = ZenohTeam(SimOptions(load_world("office"), 2, 1, "none", max_steps=10 ** 6, task="hang_task:TASK"),
                     free_endpoint())
    stop = threading.Event()
    runner = threading.Thread(target=team.run, kwargs={"stop": stop}, daemon=True)
    with caplog.at_level(logging.WARNING, logger="collective.sim.zenoh_team"):
        runner.start()
        try:
            for _ in range(300):  # bounded: 30 s
                if "r2 has begun no cycle" in caplog.text:
                    break
                time.sleep(0.1)
        finally:
            stop.set()
            runner.join(60)
    said = [r.getMessage() for r in caplog.records if "has begun no cycle" in r.getMessage()]
    assert len(said) == 1 and said[0].startswith("r2 has begun no cycle for ") and "not done" in said[0], said
