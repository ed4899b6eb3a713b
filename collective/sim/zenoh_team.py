"""A simulated team of processes: the world here, one `collective run` per robot, Zenoh between.

This process is the world process: it serves every simulated body, listens where a
person (or ``collective watch``) can reach the team, watches the key space to show
progress and measure the ring, injects the faults it was asked for at the robot's
exact step (before answering that step's sensing), and at the end asks the surviving
robots' queryables for what they hold to score their merged map. It keeps the run's
:class:`~collective.sim.report.Timeline` as the team in one process does: each body's
pose after each of its cycles (seen as the next cycle's sensing is asked for), and the
map tiles the robots publish (heard live, then what the final collection brings).
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from collective.blackboard import Blackboard, Entry
from collective.display import Display
from collective.heading import Heading
from collective.member import HeardEntry, HeardRing, Intake
from collective.observer import TeamObserver
from collective.priority import lower_priority
from collective.render import MapPicture
from collective.ring import IDLE_HOLD, Taken, Token
from collective.robot_config import PARENT_ENV, RobotConfig, robot_toml
from collective.sim import robot_names
from collective.sim.models import NOISE
from collective.sim.report import RESERVED_KEYS, Timeline, build_report, picture
from collective.sim.service import WorldService
from collective.sim.body import team_bodies
from collective.sim.team import SimOptions, build_robot
from collective.sim.world import World
from collective.task import CORE_SCHEMA, TeamView
from collective.transport.bodies import BodyServer
from collective.transport.config import ZenohSettings
from collective.transport.keys import TeamKeys
from collective.transport.link import Sample, TeamLink, open_session

log = logging.getLogger(__name__)
#: Wall-clock guard for a whole run, on top of --max-steps.
RUN_TIMEOUT = 600.0
#: How long the robots get to begin before the world says it has heard from none; and
#: how long a robot that is not done may go without beginning a cycle before the world
#: says so (its liveliness stays, so its teammates do not skip it: a behavior or a body
#: call that never returns).
START_WARN = 15.0
#: How long a robot that is not done may go without beginning a cycle before the world
#: takes it out of the mission (SIGKILL, said in the report's ``exited``): its teammates
#: would otherwise wait for it until RUN_TIMEOUT (a cycle takes milliseconds on a
#: simulated body, about a second on an emulated BrainStem).
STALL_OUT = 60.0
#: What a robot process just started gets on top of those before its first cycle is
#: late: it imports, waits for its teammates, recovers its board. One that hangs there
#: (building its task, say) is taken out too, as one that hangs between cycles.
START_GRACE = 30.0
#: How long robot processes get to stop on SIGTERM before they are killed (they take well
#: under a second; the world must exit within 2 s of its own SIGTERM).
SHUTDOWN_GRACE = 1.2


class FaultError(ValueError):
    """A ``--kill/--stop/--restart R@STEP`` that cannot be done."""


@dataclass(frozen=True)
class Fault:
    """Do ``action`` to ``robot``'s process at its ``step``-th sensing, or from then on at
    the first moment the token is where ``when`` says.

    ``when`` is ``step`` (at once), ``holding`` (``robot`` has just taken the token),
    ``idle`` (someone else has), ``passed`` (``robot`` has just handed it on: what it
    wrote so far is published) or ``holds=R`` (robot R has taken it; then ``step``
    counts R's steps, so faults on two robots can land on the same event).
    """

    action: str
    robot: str
    step: int
    when: str = "step"

    @classmethod
    def parse(cls, action: str, spec: str, robots: list[str]) -> Fault:
        """``R@STEP`` or ``R@STEP:holding|idle|passed|holds=R2``."""
        where, _, when = spec.partition(":")
        robot, sep, step = where.partition("@")
        if not sep or not robot or not (step.isascii() and step.isdigit()) or int(step) < 1:
            raise FaultError(f"--{action} {spec!r}: expected ROBOT@STEP[:holding|:idle|:passed|:holds=R] with STEP 1 "
                             f"or more, e.g. r2@40")
        if robot not in robots:
            raise FaultError(f"--{action} {spec!r}: no robot {robot!r} in a team of {', '.join(robots)}")
        when = when or "step"
        other = when.removeprefix("holds=")
        if when.startswith("holds=") and other not in robots:
            raise FaultError(f"--{action} {spec!r}: no robot {other!r} in a team of {', '.join(robots)}")
        if when not in ("step", "holding", "idle", "passed") and not when.startswith("holds="):
            raise FaultError(f"--{action} {spec!r}: {when!r} is not holding, idle, passed or holds=<robot>")
        return cls(action, robot, int(step), when)

    def __str__(self) -> str:
        """As it is given on the command line: ``r2@40`` or ``r2@40:holding``."""
        return f"{self.action} {self.robot}@{self.step}" + ("" if self.when == "step" else f":{self.when}")

    @property
    def counted(self) -> str:
        """Whose steps ``step`` counts."""
        return self.when.removeprefix("holds=") if self.when.startswith("holds=") else self.robot

    def due(self, robot_steps: int, taker: str | None, passer: str | None = None) -> bool:
        """Whether to act now, given the robot's steps, who just took the token and who just
        handed it on (if anyone)."""
        if robot_steps < self.step:
            return False
        if self.when == "step":
            return True
        if self.when == "passed":
            return passer == self.robot
        if taker is None:
            return False
        if self.when == "holding":
            return taker == self.robot
        if self.when == "idle":
            return taker != self.robot
        return taker == self.when.removeprefix("holds=")


@dataclass
class RingWatch:
    """Hop latency as seen from the world: a token sent to X until X says it took it.

    Times are the moment each message reached the world's router (its Zenoh timestamp,
    turned into this clock) when the sample has one, so that a busy world process
    does not count its own delays as the ring's.
    """

    sent: dict[tuple[int, int, str], float] = field(default_factory=dict)
    hops: list[float] = field(default_factory=list)
    taken: dict[str, int] = field(default_factory=dict)
    #: When each robot took the token, in order (for rotation times and recovery).
    taken_at: dict[str, list[float]] = field(default_factory=dict)

    def saw(self, message: Token | Taken, now: float, stamp: float | None = None) -> None:
        """``message`` seen at monotonic ``now``; ``stamp``: when it arrived, wall clock."""
        if stamp is not None:
            now = min(now, now - (time.time() - stamp))
        if isinstance(message, Token):
            self.sent.setdefault((message.epoch, message.seq, message.holder), now)
            return
        self.taken[message.by] = self.taken.get(message.by, 0) + 1
        self.taken_at.setdefault(message.by, []).append(now)
        t0 = self.sent.pop((message.epoch, message.seq, message.by), None)
        if t0 is not None:
            self.hops.append(now - t0)


def world_settings(listen: str, zenoh_config: str | None = None) -> ZenohSettings:
    """The world process's Zenoh: its config file, or a router on ``listen`` (a router
    forwards between robots that have not yet linked to each other directly, so a late
    gossip never splits the team's view of who is alive)."""
    return ZenohSettings(config_file=zenoh_config) if zenoh_config else ZenohSettings(mode="router", listen=[listen])


def check_world_start(listen: str, zenoh_config: str | None = None) -> None:
    """Open and close the world's Zenoh session: a config that does not parse or a port
    that is taken is said now (:class:`~transport.link.TransportError`), not after a
    one-robot run (``sim --solo``)."""
    with open_session(world_settings(listen, zenoh_config)):
        pass


class ZenohTeam:
    """``collective sim`` over Zenoh: run it with :meth:`run`, then ask for the report."""

    def __init__(self, options: SimOptions, listen: str = "tcp/127.0.0.1:7447",
                 faults: list[Fault] | None = None, team: str = "sim", workdir: str | None = None,
                 idle_hold: float = IDLE_HOLD, before_robots: Callable[[], None] | None = None,
                 zenoh_config: str | None = None) -> None:
        self.options, self.listen, self.faults = options, listen, list(faults or [])
        # With a zenoh config (say `collective certs`' world/zenoh.json5), the world joins
        # with it and robot rN with its sibling rN/zenoh.json5 where there is one: a TLS
        # team with access control, each process under its own identity.
        self.zenoh_config = zenoh_config
        self.task, self.task_options = options.load()
        self.display = Display(self.task, RESERVED_KEYS)
        self.idle_hold = idle_hold
        self._before_robots = before_robots  # e.g. a recorder that must not miss the start
        self.keys = TeamKeys(team)
        world = options.world
        self.starts = world.with_robots(options.robots, options.seed)
        self.names = robot_names(len(self.starts))
        if workdir is None:
            sweep_stale_workdirs()
        self._tmp = tempfile.TemporaryDirectory(prefix=WORKDIR_PREFIX) if workdir is None else None
        self.workdir = Path(workdir or self._tmp.name)  # type: ignore[union-attr]
        if self._tmp is not None:
            (self.workdir / OWNER_FILE).write_text(str(os.getpid()))
        self.procs: dict[str, subprocess.Popen] = {}
        self.fault_log: list[dict[str, object]] = []
        self._cycles_at_fault: dict[str, int] = {}
        #: Robot processes that ended on their own, and why.
        self.exited: dict[str, str] = {}
        #: Robots whose task's cycle failed, from their logs at the end (see failed_cycles).
        self.failed_cycles: dict[str, dict[str, object]] = {}
        self.dead: set[str] = set()
        self.stopped: set[str] = set()
        # What the faults chosen so far will leave each robot: killed, or hung. Kept under
        # the lock as faults are chosen (two threads may choose; injecting takes a while).
        self._doomed: set[str] = set()
        self._hung: set[str] = set()
        #: Robots a fault is being done to now (chosen, not yet done): no stall kill lands
        #: on them meanwhile (a restart's new process would be counted dead).
        self._injecting: set[str] = set()
        self.rotations = 0
        self.ring = RingWatch()
        # What the key space shows, as it happens.
        self.watcher = TeamObserver(team, self.names, self.task)
        self._lock = threading.Lock()
        self._t0 = time.monotonic()
        self.final: TeamView | None = None
        self._board = self._blank_board()  # what the survivors held at the end (see _collect)
        self._pending = list(self.faults)
        self.started = threading.Event()
        self.bytes_seen = 0
        self._lowered: set[int] = set()  # threads lowered by _background
        self.audited: dict[str, dict[tuple[str, str], int]] = {}  # responder -> what it held
        #: Coverage over time and where every body stood after each of its cycles.
        self.timeline = Timeline(world, self.starts, self.names)
        self._stood = {name: 0 for name in self.names}  # each robot's last cycle on the timeline
        #: The team's step (its fastest robot's cycles) when each robot last sensed. Robots
        #: in their own processes cycle at their own pace, so the timeline counts when a
        #: robot moved on this one clock (a straggler is late on it, not merely slower).
        self._sensed_at = {name: 0 for name in self.names}
        #: When each robot last began a cycle (monotonic), and those said to be stalled.
        self._cycled_at: dict[str, float] = {}
        #: START_GRACE for a robot process that has begun no cycle yet.
        self._grace: dict[str, float] = {}
        self._stalled: set[str] = set()
        #: Each robot's cycles when the run was over (the final collection takes a while,
        #: and the robots cycle on meanwhile: the report counts the run, not the wait).
        self._ended_at: dict[str, int] | None = None

    # -- processes ----------------------------------------------------------------------
    def _check_builds(self) -> None:
        """Build every robot's task here first, on simulated bodies: a task whose ``build()``
        fails (a bad option value, a bug) is then one line before any process starts
        (:class:`~collective.tasks.TaskError`), as in a local run, not every robot ending."""
        opts = self.options
        _, bodies = team_bodies(opts.world, self.starts, self.names, NOISE[opts.noise], opts.seed)
        for name, start, body in zip(self.names, self.starts, bodies):
            build_robot(self.task, self.task_options, opts.arbiter, name, self.names, start, body, body.spec())

    def _config(self, name: str) -> Path:
        x, y, h = self.starts[self.names.index(name)]
        # The body's spec is not written: the robot asks the world, as one started by hand does.
        config = RobotConfig(name, self.keys.team, self.names, (x, y, h),
                             self._robot_zenoh(name),
                             arbiter=self.options.arbiter, task=self.options.task,
                             task_options=dict(self.options.task_options), idle_hold=self.idle_hold)
        path = self.workdir / f"{name}.toml"
        path.write_text(robot_toml(config))
        return path

    def _robot_zenoh(self, name: str) -> ZenohSettings:
        """A robot's own config file beside the world's, if there is one; else it connects
        to where the world listens (the world's config file's endpoints, or ``listen``)."""
        world = [self.listen]
        if self.zenoh_config:
            own = Path(self.zenoh_config).resolve().parent.parent / name / "zenoh.json5"
            if own.is_file():
                return ZenohSettings(config_file=str(own))
            world = [e.replace("/0.0.0.0:", "/127.0.0.1:") for e in ZenohSettings(config_file=self.zenoh_config).endpoints()]
        return ZenohSettings(listen=["tcp/127.0.0.1:0"], connect=world)

    def _spawn(self, name: str) -> None:
        # A fresh interpreter per robot (never fork a process holding a Zenoh session).
        # The stall clock starts with the process (START_GRACE).
        self._cycled_at[name], self._grace[name] = time.monotonic(), START_GRACE
        config = self._config(name)
        with open(self.workdir / f"{name}.log", "ab") as logfile:  # the child keeps its own copy
            self.procs[name] = subprocess.Popen(
                [sys.executable, "-m", "collective", *(["-v"] if log.isEnabledFor(logging.INFO) else []),
                 "run", "--config", str(config)],
                stdout=logfile, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                env={**os.environ, PARENT_ENV: str(os.getpid())})

    def _on_cycle(self, robot: str, step: int) -> None:
        """Called by the world before it answers ``robot``'s ``step``-th sensing: the
        robot's previous cycle, motions and all, is over."""
        self._cycled_at[robot] = time.monotonic()
        self._grace.pop(robot, None)
        self._stalled.discard(robot)
        now = self.team_steps()
        self._stand(robot, step - 1, now)
        self._sensed_at[robot] = now
        self._trigger(None, {robot: step})

    def _stand(self, robot: str, step: int, at: int) -> None:
        """Put on the timeline where ``robot``'s body stands after its ``step``-th cycle,
        over by the team's step ``at``."""
        if step <= self._stood[robot]:
            return
        pose = self.world.pose(robot)
        with self._lock:
            if step > self._stood[robot]:
                self._stood[robot] = step
                self.timeline.stood(robot, pose, at)

    def _trigger(self, taker: str | None, steps: dict[str, int] | None = None, passer: str | None = None) -> None:
        """Inject every pending fault that is due (at a step, or as the token moves)."""
        with self._lock:
            due = []
            # Two stops due at once on one robot (at step 21, and when it holds the token,
            # both true): the second finds it stopped, and never happens. Nothing lands on
            # a robot once its kill is chosen (a restart brings back only the living).
            for fault in list(self._pending):
                at = (steps or {}).get(fault.counted, self.world.cycles[fault.counted] + 1)
                if fault.robot in self._doomed or (fault.action == "stop" and fault.robot in self._hung):
                    continue
                if (steps is None or fault.counted in steps) and fault.due(at, taker, passer):
                    self._pending.remove(fault)
                    # The cycles it has begun, read now: injecting takes a while, and a
                    # sensing asked again meanwhile would count as one more.
                    due.append((fault, at, self.world.cycles[fault.robot]))
                    self._injecting.add(fault.robot)
                    if fault.action == "kill":
                        self._doomed.add(fault.robot)
                    elif fault.action == "stop":
                        self._hung.add(fault.robot)
                    else:
                        self._hung.discard(fault.robot)  # restarted: it runs again
        for fault, at, begun in due:
            self._inject(fault, at, begun)

    def inject_now(self, action: str, robot: str) -> float:
        """Do ``action`` to ``robot`` now (benchmarks); returns the monotonic time it was done."""
        self._inject(Fault(action, robot, 1, "now"), self.world.cycles[robot])
        return time.monotonic()

    def rss_mb(self) -> dict[str, float]:
        """Resident memory of each running robot process, in MB (Linux)."""
        out = {}
        for name in self._running():
            try:
                status = Path(f"/proc/{self.procs[name].pid}/status").read_text()
            except OSError:
                continue
            kb = next((int(line.split()[1]) for line in status.splitlines() if line.startswith("VmRSS:")), 0)
            out[name] = kb / 1024
        return out

    def _inject(self, fault: Fault, step: int, begun: int | None = None) -> None:
        """Do ``fault`` (at ``step``); ``begun``: the robot's cycles begun when it was chosen."""
        with self._lock:
            self._injecting.add(fault.robot)
            self.fault_log.append({"robot": fault.robot, "fault": fault.action, "step": step,
                                   "when": fault.when, "t_s": round(time.monotonic() - self._t0, 3)})
            # The cycles it had begun: the world still answers the sensing a fault lands on.
            self._cycles_at_fault[fault.robot] = self.world.cycles[fault.robot] if begun is None else begun
            # Stopped or restarted: the time it is stopped is no stall (a restart's new
            # process starts the clock again).
            self._cycled_at.pop(fault.robot, None)
            self._stalled.discard(fault.robot)
        try:
            if fault.action == "stop":
                self.procs[fault.robot].send_signal(signal.SIGSTOP)
                self.stopped.add(fault.robot)
                return
            self._kill(fault.robot)
            if fault.action == "kill":
                self.dead.add(fault.robot)
            else:
                self._spawn(fault.robot)  # restart: it recovers its state from the team
            self._audit_soon()
        finally:
            with self._lock:
                self._injecting.discard(fault.robot)

    def _kill(self, name: str) -> None:
        """End ``name``'s process and wait for it (a stopped one too: SIGKILL needs no SIGCONT)."""
        proc = self.procs[name]
        proc.kill()
        proc.wait(timeout=10)
        self.stopped.discard(name)

    def _audit_soon(self) -> None:
        """What the survivors hold just after a robot is taken out or restarted, asked on a
        thread of its own: checked at the end, so that nothing they held is lost."""
        threading.Thread(target=self._audit, daemon=True).start()

    def _audit(self) -> None:
        held: dict[str, dict[tuple[str, str], int]] = {}
        self._query_boards(self._blank_board(), held_by=held)
        with self._lock:
            for responder, entries in held.items():
                mine = self.audited.setdefault(responder, {})
                for key, seq in entries.items():
                    mine[key] = max(seq, mine.get(key, 0))

    def heard(self, robot: str, prefix: str = "") -> list[Entry]:
        """``robot``'s live entries under ``prefix`` as the world has heard them so far (safe
        to ask while the team runs: the watcher takes samples on Zenoh's threads)."""
        with self._lock:
            return self.watcher.view().own(robot, prefix)

    def lost(self) -> list[str]:
        """Entries a robot that survived to the end held after a fault, and the survivors
        no longer hold (or hold only an older version of)."""
        final = {(e.owner, e.path): e.seq for e in self._board.snapshot()}
        survivors = set(self._running())
        return sorted({f"{o}/{p}" for responder, held in self.audited.items() if responder in survivors
                       for (o, p), seq in held.items() if final.get((o, p), 0) < seq})

    def audited_entries(self) -> set[tuple[str, str]]:
        """Every (owner, path) some robot held just after a fault."""
        return {key for held in self.audited.values() for key in held}

    # -- watching the key space ---------------------------------------------------------
    @property
    def rejected(self) -> int:
        """Samples of the team this process could not make sense of."""
        return self.watcher.rejected + self._intake.rejected

    def _background(self) -> None:
        """Lower the calling thread's priority, once (a Zenoh thread serving bodies or watching)."""
        if threading.get_ident() not in self._lowered:
            self._lowered.add(threading.get_ident())
            lower_priority()

    def _serve_body(self, robot: str, op: str, args: dict[str, Any]) -> Any:
        """A body request (on Zenoh's thread). A simulated body is part of its robot's control
        loop, whose thinking runs below the network (collective.robot's CONTROL_NICE): the
        world's answering runs there too, or the loop's other half competes with the ring."""
        self._background()
        return self.world.handle(robot, op, args)

    def _on_sample(self, sample: Sample) -> None:
        """Every sample of the team (on Zenoh's threads).

        Watching is bookkeeping the robots do not wait for (hops are timed by the router's
        stamps, taken before any Python runs): the threads doing it give way to the
        robots' networks on a shared machine (a decoded entry costs about what it costs a
        robot, and the world hears every robot's)."""
        self._background()
        self.bytes_seen += len(sample.payload)
        with self._lock:
            heard = self.watcher.take(sample.key, sample.payload, sample.kind)
            if isinstance(heard, HeardEntry) and heard.entry.path.startswith(Timeline.PATHS):
                self.timeline.learn(heard.entry)
                self.timeline.step_done(self.team_steps())
            elif isinstance(heard, HeardRing):
                self.ring.saw(heard.message, time.monotonic(), sample.stamp)
        if isinstance(heard, HeardRing) and self._pending:
            message = heard.message
            if isinstance(message, Taken):
                threading.Thread(target=self._trigger, args=(message.by,), daemon=True).start()
            elif any(f.when == "passed" for f in self._pending):
                threading.Thread(target=self._trigger, args=(None, None, message.sender), daemon=True).start()

    # -- the run --------------------------------------------------------------------------
    def run(self, progress: Callable[[ZenohTeam], None] | None = None, every: int = 25,
            stop: threading.Event | None = None, hold: threading.Event | None = None) -> str:
        """Start the world and the robots, wait for the task to end (or, with ``hold``,
        until it is set: benchmarks keep an idle team up), then collect. With ``stop``
        set, it ends at once ("interrupted"), skipping the collection."""
        self._stop = stop or threading.Event()
        opts = self.options
        self._intake = Intake(self.keys, self.names)
        settings = world_settings(self.listen, self.zenoh_config)
        self._where = settings.where()
        with open_session(settings) as session:
            world = self.world = WorldService(opts.world, self.starts, self.names, NOISE[opts.noise], opts.seed,
                                              self._on_cycle)
            try:
                with BodyServer(session, self.keys, self._serve_body), \
                        TeamLink(session, self.keys, self._on_sample, watch=("bb", "ring"), stamps=True) as link:
                    self.link = link
                    if self._before_robots is not None:
                        self._before_robots()
                    self._t0 = time.monotonic()
                    for name in self.names:
                        self._spawn(name)
                    self._check_builds()  # while the robots start: a failure shuts them down
                    self.started.set()
                    while True:
                        self._ended_at = None
                        done = self._wait(world, progress, hold)
                        self._ended_at = dict(world.cycles)
                        if self._stop.is_set():
                            return "interrupted"
                        self.final = self._collect_unless_stopped()
                        if done in ("max_steps", "held", "no_survivors") or self._confirmed():
                            return "interrupted" if self._stop.is_set() else done
            finally:
                self._shutdown()
                self.failed_cycles = failed_cycles(self.workdir, self.names)

    def _wait(self, world: WorldService, progress: Callable[[ZenohTeam], None] | None,
              hold: threading.Event | None) -> str:
        deadline = time.monotonic() + RUN_TIMEOUT
        unheard = time.monotonic() + START_WARN
        while time.monotonic() < deadline:
            if unheard and time.monotonic() > unheard and self.team_steps() == 0:
                unheard = 0.0  # said once
                log.warning("no robot has begun a cycle after %.0f s: can they reach the world on %s? (%s)",
                            START_WARN, self._where, self._logs_hint(self.workdir))
            if hold is not None:
                while not hold.wait(0.05) and not self._stop.is_set():
                    pass
                return "held"
            if self._stop.wait(0.02):
                return "interrupted"
            with self._lock:
                # Each rotation gives every robot in the ring one turn: a robot that was
                # in it all along has had as many turns as there were rotations, and one
                # restarted (or late) fewer.
                self.rotations = max((self.ring.taken.get(n, 0) for n in self._running()), default=0)
            if progress:
                progress(self)
            running = self._running()
            with self._lock:
                reasons = {n: v.done for n, v in self.watcher.robots.items() if v.done is not None}
            if running and set(running) <= set(reasons):
                # A robot's done entry comes after its last cycle: the queryables now hold
                # the final boards, and _collect asks them.
                return self.task.team_done([reasons[n] for n in running])
            if not running:
                return "no_survivors"  # every robot died or hung: nobody is left to finish
            self._say_stalled(running, reasons)
            if max(world.cycles.values()) >= self.options.max_steps:
                return "max_steps"
            for name, proc in list(self.procs.items()):
                if name not in self.dead and proc.poll() is not None and \
                        not any(f["robot"] == name for f in self.fault_log):
                    self._exited(name, proc.returncode)
        return "max_steps"

    def _say_stalled(self, running: list[str], done: dict[str, str]) -> None:
        """Say once of each robot still working that has begun no cycle for START_WARN, and
        take out of the mission one that has begun none for STALL_OUT."""
        now = time.monotonic()
        for name in running:
            since = self._cycled_at.get(name)
            if since is None:
                continue
            if name in done:  # a robot that is done begins no cycles, and is not stalled (it may resume)
                self._cycled_at[name] = now
                continue
            late = now - since - self._grace.get(name, 0.0)
            if late > STALL_OUT:
                with self._lock:  # as a kill chosen for a fault: nothing else lands on it now
                    if name in self._doomed or name in self._injecting:
                        continue
                    self._doomed.add(name)
                    self._cycles_at_fault[name] = self.world.cycles[name]
                log.error("%s has begun no cycle for %.0f s: taking it out of the mission (%s)", name, now - since,
                          self._logs_hint(self.workdir))
                self._kill(name)
                self.exited[name] = f"stalled: began no cycle for {now - since:.0f} s, killed"
                self.dead.add(name)
                self._audit_soon()
            elif name not in self._stalled and late > START_WARN:
                self._stalled.add(name)
                log.warning("%s has begun no cycle for %.0f s and is not done: a behavior or body call that "
                            "never returns? Its teammates still count it alive; it is taken out after %.0f s. "
                            "(%s)", name, now - since, STALL_OUT, self._logs_hint(self.workdir))

    def _exited(self, name: str, code: int) -> None:
        """A robot process ended on its own: say why (its log's last line, read now: the log
        goes with a temporary folder), and count it out of the mission."""
        path = self.workdir / f"{name}.log"
        try:
            lines = [line for line in path.read_text(errors="replace").splitlines() if line.strip()]
        except OSError:
            lines = []
        why = f"exit {code}" + (f": {lines[-1].strip()}" if lines else "")
        log.error("robot %s ended: %s (%s)", name, why, self._logs_hint(path))
        self.exited[name] = why
        self.dead.add(name)

    def _logs_hint(self, path: Path) -> str:
        """Where to read the robots' logs: ``path`` when kept, else how to keep them (a
        temporary folder goes with the run)."""
        return f"see {path}" if self._tmp is None else "sim --logs DIR keeps the robots' logs"

    def _confirmed(self) -> bool:
        """Whether every running robot's own board still says it is done: a task may take its
        word back (a teammate died), and the key space may have shown an older state."""
        if self.final is None:
            return False
        running = self._running()
        if all(self.final.value(n, "done") is not None for n in running):
            return True
        with self._lock:  # watch again from what the boards now say
            for n in running:
                self.watcher.robots[n].done = self.final.value(n, "done")
        self.final = None
        return False

    def _running(self) -> list[str]:
        """The robots still in the mission: not killed, not hung, and not faulted (a robot
        whose body or task keeps failing leaves the ring and says why on its ``fault``)."""
        faulted = self.faulted()
        return [n for n in self.names if n not in self.dead and n not in self.stopped and n not in faulted]

    def faulted(self) -> dict[str, str]:
        """Robots whose board says they faulted, and why (what the watcher last heard)."""
        robots = self.watcher.robots
        return {n: v.fault for n in self.names if (v := robots.get(n)) is not None and v.fault is not None}


    def _blank_board(self) -> Blackboard:
        return Blackboard("world", validator=(CORE_SCHEMA + self.task.schema).check)

    def _query_boards(self, board: Blackboard, held_by: dict[str, dict[tuple[str, str], int]] | None = None) -> None:
        """Ask every robot's queryable for what it holds; merge it into ``board`` and, per
        answering robot, note ``(owner, path) -> seq`` in ``held_by``."""
        for key, payload, responder in self.link.fetch_from(self.keys.board("*"), timeout=2.0):
            entries = self._intake.entries([(key, payload)], "collection")
            board.merge(entries)
            if held_by is not None and responder:
                for entry in entries:
                    held_by.setdefault(responder, {})[(entry.owner, entry.path)] = entry.seq

    def _collect_unless_stopped(self) -> TeamView | None:
        """:meth:`_collect` on a thread of its own, given up if a stop comes meanwhile (a
        query can take its whole timeout, and stopping must not)."""
        got: list[TeamView] = []
        worker = threading.Thread(target=lambda: got.append(self._collect()), name="collect", daemon=True)
        worker.start()
        while worker.is_alive() and not self._stop.wait(0.02):
            worker.join(0.0)
        return got[0] if got else None

    def _collect(self) -> TeamView:
        """What the surviving robots hold, merged: each owner's entries as they have them."""
        board = self._blank_board()
        self._query_boards(board)
        self._board = board
        return TeamView.of(self.names, board.snapshot(), self.options.world, self.starts, self.task_options)

    def _shutdown(self) -> None:
        """Stop every robot process: SIGTERM, and SIGKILL for any still up after its grace."""
        for name, proc in self.procs.items():
            if proc.poll() is None:
                if name in self.stopped:
                    proc.send_signal(signal.SIGCONT)
                proc.terminate()
        deadline = time.monotonic() + SHUTDOWN_GRACE
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(deadline - time.monotonic(), 0.01))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    # -- what a run shows -------------------------------------------------------------------
    def view(self) -> TeamView:
        """The final boards once collected; until then, what the key space has shown."""
        if self.final is not None:
            return self.final
        with self._lock:
            return self.watcher.view(self.options.world, self.starts, self.task_options)

    def team_steps(self) -> int:
        """The team's makespan so far: the cycles of the robot that has made the most."""
        return max(self._counted().values(), default=0)

    def _counted(self) -> dict[str, int]:
        """Each robot's cycles as the run ended (see _ended_at), or so far while it runs."""
        return self._ended_at or self.world.cycles

    def progress_line(self) -> str:
        """The task's progress line for the team as the world sees it now."""
        return self.display.progress(self.view())

    def _live_view(self) -> TeamView | None:
        """The team with dead, hung and faulted robots' bodies as walls, started from the survivors."""
        world = self.options.world
        blocked = world.blocked.copy()
        running = self._running()
        for name in set(self.names) - set(running):
            x, y = self.world.physics.cells[self.names.index(name)]
            blocked[y, x] = True
        survivors = [(*self.world.physics.cells[self.names.index(n)], Heading.NORTH) for n in running]
        if not survivors:
            return None
        alive_world = World(world.name, blocked, survivors, world.cell_inches, world.sonar_range_ft)
        view = self.view()
        return TeamView(view.members, view.entries, alive_world, survivors, view.options)

    def picture(self, title: str = "") -> MapPicture:
        """The team's map as the world sees it now, with each robot's pose and track."""
        view = self.view()
        with self._lock:
            views = {n: v for n, v in self.watcher.robots.items() if n in self.names}
            poses = {n: v.pose for n, v in views.items() if v.pose is not None}
            paths = {n: v.route() for n, v in views.items()}
        return picture(self.options.world, self.display.draw(view), poses, paths, title)

    def _close_timeline(self) -> None:
        """Every robot's last cycle, and the tiles only the final collection brought (a
        robot publishes at its token turns, and its last ones may not have been heard)."""
        for name in self.names:  # a last cycle ends a step after it began
            self._stand(name, self._whole_cycles(name), min(self._sensed_at[name] + 1, self.team_steps()))
        with self._lock:
            for entry in self._board.snapshot():
                if entry.path.startswith(Timeline.PATHS):
                    self.timeline.learn(entry)
            self.timeline.step_done(self.team_steps())

    def _whole_cycles(self, robot: str) -> int:
        """The cycles ``robot`` did: for one killed or stopped, those it had begun when the
        fault came (at its step N, N - 1), not the sensing the world answered after."""
        cycles = self._counted()[robot]
        return min(cycles, self._cycles_at_fault.get(robot, cycles)) if robot in self.dead | self.stopped else cycles

    def _why_not(self, fault: Fault) -> str:
        """Why a fault asked for never happened."""
        if fault.robot in self.exited:
            return f"{fault.robot} had left the mission first ({self.exited[fault.robot]})"
        last = next((e for e in reversed(self.fault_log) if e["robot"] == fault.robot), None)
        if last is not None and last["fault"] != "restart":
            return f"{fault.robot} was {'killed' if last['fault'] == 'kill' else 'stopped'} at its step {last['step']} first"
        return "the mission ended first"

    def report(self, done: str, wall_s: float) -> dict[str, object]:
        """The run's report (README, "The report"), with the faults, survivors and rejections."""
        steps = [self._whole_cycles(n) for n in self.names]
        self._close_timeline()
        result = build_report(self.options.world, self.options.seed, self.starts, steps, done, self.rotations,
                              self.ring.hops, wall_s, self.task.name, self.display.figures(self.view()),
                              self.timeline, self.options.solo_steps)
        result["transport"] = "zenoh"
        result["faults"] = list(self.fault_log)
        result["survivors"] = self._running()
        if faulted := self.faulted():
            result["faulted"] = faulted
        if self.failed_cycles:
            result["failed_cycles"] = self.failed_cycles
        if self.exited:
            result["exited"] = dict(self.exited)
        if self.rejected:
            latest = [*self.watcher.intake.reasons, *self._intake.reasons]
            result["rejected"] = {"count": self.rejected, "latest": latest[-1] if latest else ""}
        if self._pending:
            result["faults_not_done"] = [f"{f} ({self._why_not(f)})" for f in self._pending]
        if self.fault_log or self.exited:
            result["lost_entries"] = len(self.lost())
        if self.fault_log or faulted or self.exited:
            live = self._live_view()
            figures = self.display.figures(live) if live is not None else {}
            if "coverage" in figures:
                result["coverage_live"] = figures["coverage"]
        return result


#: The line a robot process logs for each cycle of a streak of failures (collective.robot).
_FAILED = re.compile(r": task failure \d+ in a row: (.*)$")


def failed_cycles(workdir: Path, names: Sequence[str]) -> dict[str, dict[str, object]]:
    """Per robot whose task's cycle failed, how many cycles did (at least: a faulted robot
    stops saying so) and the latest failure, from the robots' logs, read before their
    temporary folder goes (the report's ``failed_cycles``)."""
    out: dict[str, dict[str, object]] = {}
    for name in names:
        try:
            text = (workdir / f"{name}.log").read_text(errors="replace")
        except OSError:
            continue
        said = [m.group(1) for line in text.splitlines() if (m := _FAILED.search(line))]
        if said:
            out[name] = {"cycles": len(said), "latest": said[-1]}
    return out


#: A run's temporary folder (robot configs and logs, unless --logs keeps them), and the
#: file in it naming the world process that made it.
WORKDIR_PREFIX = "collective-sim-"
OWNER_FILE = "world.pid"


def sweep_stale_workdirs(root: str | None = None) -> list[Path]:
    """Remove the temporary folders of runs whose world process is gone without cleaning
    up (SIGKILLed); returns them. A folder whose owner may still run, or that names none,
    is left alone."""
    swept = []
    for folder in Path(root or tempfile.gettempdir()).glob(WORKDIR_PREFIX + "*"):
        try:
            pid = int((folder / OWNER_FILE).read_text())
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
            swept.append(folder)
        except (OSError, ValueError):  # no owner said, unreadable, or someone else's process
            continue
    return swept


#: The start of the ephemeral port range, when the system's cannot be read (Linux's default).
_EPHEMERAL_LOW = 32768


def free_endpoint() -> str:
    """A loopback TCP endpoint nobody is listening on (for tests and parallel runs).

    Its port lies below the system's ephemeral range: a port the kernel hands out (to
    a connection, or to a robot listening on port 0) could be taken between this probe
    and the router's bind, and a port below the range is only taken by asking for it.
    """
    import random
    import socket

    try:
        low = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        low = _EPHEMERAL_LOW
    pick = random.SystemRandom()  # not the runs' seeded streams: a port is no part of a run
    for _ in range(64):
        port = pick.randrange(max(1024, low - 16384), max(1025, low))
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return f"tcp/127.0.0.1:{port}"
    with socket.socket() as s:  # every pick taken: what the kernel gives
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"
