"""A simulated team in one process (``--transport local``) and its report.

Robots take their cycles in ring order; after each robot's cycle its new entries are
merged into every teammate's board, as the thesis's file transfer did once a cycle.
The team knows no task: it builds each robot through the task it is given.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

from collective.arbiter import ARBITERS, Cycle
from collective.body import FAULT_AFTER, Body, BodySpec
from collective.display import Display
from collective.heading import Heading
from collective.render import MapPicture
from collective.sim import robot_names
from collective.sim.body import team_bodies
from collective.sim.models import NOISE
from collective.sim.report import RESERVED_KEYS, Timeline, build_report, picture
from collective.sim.world import World
from collective.stopping import CycleInterrupted
from collective.teamcopy import Shared
from collective.task import RobotSetup, Task, TeamView, done_reason
from collective.tasks import DEFAULT_TASK, TaskError, load_task
from collective.text import failure

log = logging.getLogger(__name__)
#: A cycle running this long (seconds) is stuck: a stop signal interrupts it (a simulated
#: robot's cycle takes well under a millisecond, an emulated BrainStem's a second or so).
STUCK_AFTER = 5.0


@dataclass
class SimRobot:
    """One simulated robot: its board, its cycle and its body."""

    name: str
    board: Any
    cycle: Cycle[Any]
    body: Body
    steps: int = 0
    #: Its cycles that failed in a row (the task raised).
    failures: int = 0
    #: Why its cycles kept failing: it is out of the mission from then on.
    fault: str | None = None
    #: Every cycle of it that failed, and the latest failure (the report's ``failed_cycles``).
    failed_cycles: int = 0
    last_failure: str = ""

    @property
    def done(self) -> bool:
        return self.board.blackboard.read("done") is not None


@dataclass
class SimOptions:
    """Everything that decides a simulated run."""

    world: World
    robots: int = 2
    seed: int = 1
    noise: str = "realistic"
    max_steps: int = 20000
    arbiter: str = "winner-take-all"
    task: str = DEFAULT_TASK
    #: The task's options as given (CLI or TOML); the task's defaults fill the rest.
    task_options: dict[str, object] = field(default_factory=dict)
    #: One robot's makespan on the same world, seed, noise and task: the report then
    #: gives the team's ``steps_x_n`` against it (it does not change the run).
    solo_steps: int | None = None

    def load(self) -> tuple[Task, dict[str, object]]:
        """The task and its resolved options (raises on an unknown task or option)."""
        from collective.task import resolve_options

        task = load_task(self.task)
        return task, resolve_options(task.options, self.task_options, task.name)


def build_robot(task: Task, options: dict[str, object], arbiter: str, name: str, members: list[str],
                start: tuple[int, int, Heading], body: Body, spec: BodySpec,
                clock: Callable[[], float] | None = None, shared: Shared | None = None) -> SimRobot:
    """One robot of ``task`` over ``body``; ``shared``: what it shares with the other robots
    of the process."""
    setup = RobotSetup(name, members, start, spec, dict(options), clock, shared=shared)
    try:
        built = task.build(setup, body, ARBITERS[arbiter]())
    except Exception as err:  # the task's code: its author wants the traceback, the user one line
        log.error("%s: the task's build() failed", name, exc_info=err)
        raise TaskError(f"task {task.name}: build() failed for {name}: {failure(err)}") from None
    return SimRobot(name, built.board, built.cycle, body)


@dataclass
class LocalTeam:
    """Every robot of a team stepping in one process."""

    options: SimOptions
    task: Task
    robots: list[SimRobot] = field(default_factory=list)
    starts: list[tuple[int, int, Heading]] = field(default_factory=list)
    hop_seconds: list[float] = field(default_factory=list)
    rotations: int = 0
    #: Every cell each robot has stood on, in order (for drawing tracks).
    paths: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    #: When a list, each robot cycle's duration (cycle and publication) is appended.
    cycle_seconds: list[float] | None = None
    #: Per robot, (seq, digest) of its last publication: what every teammate holds of it.
    published: dict[str, tuple[int, int]] = field(default_factory=dict)
    #: Coverage over time and where every robot stood at every step (t90, travel overlap).
    timeline: Timeline | None = None
    #: What the boards share: the team copy, fed here once per publication.
    shared: Shared = field(default_factory=Shared)
    #: Teammates' entries the boards refused (their schema's checker said no), and the latest why.
    rejected: tuple[int, str] = (0, "")
    #: The task's options, defaults included (the report's and the pictures' view shows them).
    task_options: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.display = Display(self.task, RESERVED_KEYS)
        self._cycle: tuple[str, float] | None = None  # the robot whose cycle runs, since when

    def interrupt_stuck(self) -> None:
        """Called from a signal handler: a robot's cycle that has run for :data:`STUCK_AFTER`
        never comes back to see the stop at the end of its step (a behavior or body call
        that never returns), so it is interrupted where it is, and the run ends without
        its report."""
        cycle = self._cycle
        if cycle is not None and time.monotonic() - cycle[1] >= STUCK_AFTER:
            log.warning("%s's cycle has run for %.0f s: interrupting it (a behavior or body call that never "
                        "returns?)", cycle[0], time.monotonic() - cycle[1])
            raise CycleInterrupted

    @classmethod
    def build(cls, options: SimOptions, clock: Callable[[], float] = time.time,
              bodies: list[tuple[Body, BodySpec]] | None = None) -> LocalTeam:
        """A team of ``options``; ``bodies`` (with what each is) replaces the simulated ones
        (emulated BrainStems, say), on the same starts."""
        task, values = options.load()
        world = options.world
        starts = world.with_robots(options.robots, options.seed)
        names = robot_names(len(starts))
        if bodies is None:
            _, sim = team_bodies(world, starts, names, NOISE[options.noise], options.seed)
            bodies = [(b, b.spec()) for b in sim]
        team = cls(options, task, starts=starts, timeline=Timeline(world, starts, names), task_options=values)
        for name, start, (body, spec) in zip(names, starts, bodies):
            team.robots.append(build_robot(task, values, options.arbiter, name, names, start, body, spec, clock,
                                           team.shared))
            team.robots[-1].board.blackboard.subscribe(team._learn, Timeline.PATHS, own=True)
        for robot in team.robots:
            team.paths[robot.name] = [robot.board.cell]
            team._share(robot)
        return team

    def _learn(self, e: Any) -> None:
        """A robot wrote ``e`` on its board: the timeline takes it."""
        if self.timeline is not None:
            self.timeline.learn(e)

    def _share(self, sender: SimRobot) -> None:
        """Merge the sender's new own entries into every teammate's board.

        What is the same for every receiver is done once: the sender's publication (its
        section and what is new in it), checking the new entries (every board runs the
        same task), and what the boards derive from them (poses, walked cells, the team's
        map layers composed), in the team copy they share (:mod:`collective.teamcopy`);
        each teammate's board then takes the section in, and brings its own view up to
        date from the copy when it next looks (its own copy still wins).
        """
        others = [r for r in self.robots if r is not sender]
        if not others:
            return
        pub = sender.board.blackboard.publication(self.published.get(sender.name, (0, 0)))
        self.published[sender.name] = pub.top
        refused = others[0].board.blackboard.refused(pub.delta)
        checked = not refused
        if refused:  # every board runs the same task: what one refuses, all do
            self.rejected = (self.rejected[0] + len(refused), refused[-1][1])  # the reason names the entry
        t0 = time.perf_counter()
        copy = self.shared.team
        if copy is not None:
            bad = {id(e) for e, _ in refused}
            for e in pub.delta:
                if id(e) not in bad:
                    copy.take(e)
        for other in others:
            other.board.blackboard.adopt(pub, checked)
        # A hop's time is a teammate's share of taking the publication in (its view takes
        # the changed cells in when it next looks, in its own cycle).
        self.hop_seconds.append((time.perf_counter() - t0) / len(others))

    def step(self) -> bool:
        """One rotation: every unfinished robot runs a cycle. Returns whether any did."""
        active = False
        for robot in self.robots:
            if robot.fault is not None:
                continue
            t0 = time.perf_counter()
            began = False
            try:
                if robot.done and not self._resumed(robot):
                    continue
                active = began = True
                self._cycle = (robot.name, time.monotonic())
                try:
                    robot.cycle.run(robot.board)
                finally:
                    self._cycle = None
                robot.board.publish()
                reason = done_reason(self.task, robot.board)
            except Exception as err:  # a bug in the task: that robot is out, the rest go on
                if began:
                    robot.steps += 1  # a cycle that failed is a step, as a world serving bodies counts it
                self._failed(robot, err)
                continue
            robot.failures = 0
            if reason is not None:
                robot.board.blackboard.put("done", reason, "runtime")
            if self.cycle_seconds is not None:
                self.cycle_seconds.append(time.perf_counter() - t0)
            robot.steps += 1
            if self.timeline is not None:
                self.timeline.stood(robot.name, robot.board.pose, self.rotations + 1)
            if robot.board.cell != self.paths[robot.name][-1]:
                self.paths[robot.name].append(robot.board.cell)
            self._share(robot)
        if active:
            self.rotations += 1
            if self.timeline is not None:
                self.timeline.step_done(self.rotations)
        return active

    def _failed(self, robot: SimRobot, err: Exception) -> None:
        """``robot``'s task raised. As in a robot process, the traceback is logged once, and
        :data:`FAULT_AFTER` failures in a row fault the robot: it says so on its board and
        leaves the team, whose boards stop counting it alive (as liveliness does between
        robot processes)."""
        if robot.failures == 0:
            log.error("%s: the task's cycle failed", robot.name, exc_info=err)
        why = failure(err)
        robot.failures += 1
        robot.failed_cycles, robot.last_failure = robot.failed_cycles + 1, why
        log.warning("%s: task failure %d in a row: %s", robot.name, robot.failures, why)
        if robot.failures < FAULT_AFTER:
            return
        robot.fault = why
        log.warning("%s: task faulted, leaving the team: %s", robot.name, robot.fault)
        robot.board.blackboard.put("fault", robot.fault, "runtime")
        try:
            robot.board.publish()  # what it had derived, for the teammates' boards
        except Exception as again:  # the failure may well be the publishing itself
            log.warning("%s: its board's last publish failed too: %s", robot.name, failure(again))
        self._share(robot)
        alive = self.running()
        for other in self.robots:
            if other.fault is None:
                other.board.blackboard.update("team/alive", alive, "membership")

    def running(self) -> list[str]:
        """The robots still in the mission (not faulted), by name."""
        return [r.name for r in self.robots if r.fault is None]

    def _resumed(self, robot: SimRobot) -> bool:
        """A finished robot whose task takes its word back works again (as in a robot process)."""
        if done_reason(self.task, robot.board) is not None:
            return False
        robot.board.blackboard.take("done", "runtime")
        return True

    def run(self, progress: Callable[[LocalTeam], None] | None = None, every: int = 25,
            stop: threading.Event | None = None) -> str:
        """Run until every robot is done, ``max_steps``, or ``stop``; returns how it ended."""
        while self.rotations < self.options.max_steps and self.step():
            if stop is not None and stop.is_set():
                return "interrupted"
            if progress and self.rotations % every == 0:
                progress(self)
        running = [r for r in self.robots if r.fault is None]
        if not running:
            return "no_survivors"
        if not all(r.done for r in running):
            return "max_steps"
        return self.task.team_done([r.board.blackboard.read("done") for r in running])

    # -- what a run shows ------------------------------------------------------------------
    def view(self) -> TeamView:
        """Every robot's own entries, as its own board holds them."""
        names = [r.name for r in self.robots]
        entries = {r.name: r.board.blackboard.delta({}, owners=[r.name]) for r in self.robots}
        return TeamView(names, entries, self.options.world, self.starts, self.task_options)

    def team_steps(self) -> int:
        return max((r.steps for r in self.robots), default=0)

    def progress_line(self) -> str:
        return self.display.progress(self.view())

    def picture(self, title: str = "") -> MapPicture:
        poses = {r.name: r.board.pose for r in self.robots}
        return picture(self.options.world, self.display.draw(self.view()), poses, self.paths, title)

    def report(self, done: str, wall_s: float) -> dict[str, object]:
        result = build_report(self.options.world, self.options.seed, self.starts, [r.steps for r in self.robots],
                              done, self.rotations, self.hop_seconds, wall_s, self.task.name,
                              self.display.figures(self.view()), self.timeline, self.options.solo_steps)
        result.update(transport="local", faults=[], survivors=self.running())
        if faulted := {r.name: r.fault for r in self.robots if r.fault is not None}:
            result["faulted"] = faulted
        if failed := {r.name: {"cycles": r.failed_cycles, "latest": r.last_failure}
                      for r in self.robots if r.failed_cycles}:
            result["failed_cycles"] = failed
        if self.rejected[0]:
            result["rejected"] = {"count": self.rejected[0], "latest": self.rejected[1]}
        return result


def solo_steps(options: SimOptions, stop: threading.Event | None = None) -> tuple[int, str]:
    """One robot's makespan on the world, seed, noise, task and arbiter of ``options``, in
    one process, and how its run ended: the yardstick of the report's ``steps_x_n``."""
    solo = LocalTeam.build(replace(options, robots=1, solo_steps=None))
    done = solo.run(stop=stop)
    return solo.team_steps(), done
