"""The board every task builds on: a blackboard plus where the robots are.

Behaviors stay independent: everything they share is on the blackboard. A
:class:`TaskBoard` only derives, from its entries, what every task's behaviors look up
fast: this robot's pose and track (``pose``, ``track/<k>``), where the live teammates
are, and who has finished (``done``). A task's own board subclasses it and adds its
knowledge (the mapping task adds the team map). Validation of teammates' entries goes
through the task's :class:`~collective.task.Schema` plus the runtime's own paths.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from types import MappingProxyType
from typing import Any, Mapping

from collective.blackboard import Blackboard, Entry, ValueCheck
from collective.heading import Heading
from collective.task import TRACK_CHUNK, UNDECLARED, Cell, Pose, RobotSetup, Schema, core_schema
from collective.teamcopy import TeamCopy, team_copy, track_cells

log = logging.getLogger(__name__)
#: How many rejection reasons a board keeps (each is logged as it happens).
REJECTIONS_KEPT = 100


class TaskBoard:
    """A robot's blackboard, its pose and track, and its teammates' positions."""

    #: Prefixes of the teammates' paths :meth:`on_entry` derives knowledge from (the
    #: runtime's own pose, track and liveliness come on top); ``None``: every entry. It
    #: speaks for the ``on_entry`` of the class that sets it: a subclass that overrides
    #: ``on_entry`` without setting it again gets every entry.
    watched: tuple[str, ...] | None = None

    def __init__(self, setup: RobotSetup, schema: Schema = Schema(), team: TeamCopy | None = None,
                 bound: int = 1 << 20) -> None:
        """``team``: the team copy a task's board made (one that derives more, such as the
        map); by default the process's (``setup.shared``) or one of the board's own.
        ``bound``: how far from the origin a teammate's pose and track may lie (a map's
        bound, for a task that keeps one)."""
        self.setup = setup
        self.robot = setup.robot
        self.members = list(setup.members)
        self.clock = setup.clock or time.time
        self.schema = core_schema(bound) + schema
        self.blackboard = Blackboard(setup.robot, self.clock, self.check, self._undeclared, self._value_check)
        #: What this robot knows of its team's poses and walks (shared by the process's
        #: boards when it hosts the team, which then feeds it: this board does not).
        self.team = team if team is not None else team_copy(setup.shared, TeamCopy)
        self._feeds = setup.shared is None
        #: Where each robot stands, this one included (the team copy's, read only).
        self.poses: Mapping[str, Pose] = MappingProxyType(self.team.poses)
        #: Cells any teammate has stood on (``cell in team_walked``), and cells this robot has.
        self.team_walked = _Walked(self.team, self.robot)
        self.own_walked: set[Cell] = set()
        self._track: list[int] = []
        self._track_chunk = 0
        # The latest reasons only: a rogue peer must not grow a robot's memory.
        self.rejected: deque[str] = deque(maxlen=REJECTIONS_KEPT)
        # teammates(), until a pose (the copy's count of moves) or the liveliness changes
        self._mates: dict[str, Pose] | None = None
        self._mates_moves = -1
        self._task_paths = self._task_watch()
        # A board that feeds its own copy hears the copy's paths; one sharing the process's
        # does not (the process feeds it once for all of its boards).
        fed = self.team.paths if self._feeds else ()
        self.blackboard.subscribe(self._on_entry, None if self._task_paths is None else
                                  ("team/alive", *fed, *self._task_paths))
        for e in self.blackboard.restore_own(setup.recovered):
            if not e.deleted:
                self.recover(e)
        x, y, h = setup.start
        self.set_pose(x, y, h)

    def _undeclared(self, path: str) -> str | None:
        """Why this robot may not write ``path``: no path of the schema covers it, so every
        teammate would refuse it."""
        if self.schema.owner(path) is None:
            return f"{UNDECLARED} (declare it in the task's schema)"
        return None

    def _value_check(self, path: str) -> ValueCheck | None:
        """The check of the values this robot writes under ``path``: its declaration's, as
        every teammate's board checks them."""
        declared = self.schema.owner(path)
        return None if declared is None else declared.check

    # -- hooks for a task's board --------------------------------------------------------------
    def check(self, e: Entry) -> str | None:
        """Why a teammate's entry is unusable (asked before the board stores it)."""
        return self.schema.check(e)

    def on_entry(self, e: Entry) -> None:
        """A teammate's entry was stored (own writes and tombstones never reach here);
        only entries under :attr:`watched` reach it, when that is set."""

    def recover(self, e: Entry) -> None:
        """Take back one of this robot's own entries after a restart."""
        if e.path.startswith("track/"):
            cells = track_cells(e.value)
            self.own_walked.update(cells)
            chunk = e.path.split("/")[1]
            if chunk.isdigit() and int(chunk) >= self._track_chunk:
                self._track_chunk = int(chunk)
                self._track = [v for c in cells for v in c]

    def publish(self) -> int:
        """Put what the cycle derived on the blackboard; returns how many entries (none here)."""
        return 0

    # -- derived knowledge ---------------------------------------------------------------------
    def _task_watch(self) -> tuple[str, ...] | None:
        """The prefixes the task's ``on_entry`` wants (``None``: every entry), as declared
        by the class whose ``on_entry`` it is."""
        owner = next(c for c in type(self).__mro__ if "on_entry" in c.__dict__)
        if owner is TaskBoard:
            return ()  # the task derives nothing: the runtime's own paths are enough
        return owner.__dict__.get("watched")

    def _on_entry(self, e: Entry) -> None:
        if e.path == "team/alive":
            self._mates = None
        if e.owner == self.robot:
            return
        if self._feeds:
            self.team.take(e)  # a copy takes in the tombstones it has a use for
        if e.deleted:
            return
        if self._task_paths is None or e.path.startswith(self._task_paths):
            self.on_entry(e)

    def reject(self, why: str) -> None:
        """Note a rejection (kept bounded) and log it."""
        self.rejected.append(why)
        log.warning("%s rejected %s", self.robot, why)

    # -- own state -----------------------------------------------------------------------------
    @property
    def pose(self) -> Pose:
        return self._pose

    @property
    def cell(self) -> Cell:
        x, y, _ = self._pose
        return x, y

    @property
    def heading(self) -> Heading:
        return self._pose[2]

    def set_pose(self, x: int, y: int, heading: Heading, writer: str = "actuators") -> None:
        """Record where this robot is; a new cell joins its track."""
        self._pose = (x, y, heading)
        self.team.place(self.robot, self._pose)
        self.blackboard.put("pose", [x, y, int(heading)], writer)
        if (x, y) not in self.own_walked:
            self.own_walked.add((x, y))
            self._track += [x, y]
            self.blackboard.put(f"track/{self._track_chunk}", list(self._track), writer)
            if len(self._track) >= 2 * TRACK_CHUNK:
                self._track, self._track_chunk = [], self._track_chunk + 1

    @property
    def finished(self) -> bool:
        """Whether the runtime has marked this robot done."""
        return self.blackboard.read("done") is not None

    def option(self, name: str) -> Any:
        """A task option's value for this robot."""
        return self.setup.options[name]

    # -- questions behaviors ask ---------------------------------------------------------------
    def teammates(self) -> dict[str, Pose]:
        """Where the live teammates are. A robot gone from ``team/alive`` (written by the
        robot's process from liveliness; absent means everyone is alive) is left out: its
        last published pose may be cells behind its body."""
        if self._mates is None or self._mates_moves != self.team.moves:
            self._mates_moves = self.team.moves
            alive = self.blackboard.read("team/alive")
            self._mates = {r: p for r, p in self.poses.items() if r != self.robot and (alive is None or r in alive)}
        return self._mates

    def alive_mates(self) -> set[str]:
        """The teammates this robot's process hears alive (``team/alive``; absent, every
        member), whether or not their pose has reached this board yet: a done rule about
        "everyone" looks at these, since :meth:`teammates` holds only those with a pose."""
        alive = self.blackboard.read("team/alive")
        return set(self.members if alive is None else alive) - {self.robot}

    def stopped_teammates(self) -> set[str]:
        """Live teammates that will not move again: they are done."""
        return {r for r in self.teammates() if self.blackboard.read("done", owner=r) is not None}

    def teammate_at(self, cell: Cell) -> str | None:
        """The live teammate standing on ``cell``, if any (the first named, if several)."""
        here = self.team.at.get(cell)  # usually nobody
        if not here:
            return None
        mates = self.teammates()
        if len(here) == 1:
            return here[0] if here[0] in mates else None
        return next((r for r in mates if r in here), None)


class _Walked:
    """The cells some teammate of ``robot`` has stood on, as a container (``cell in it``)."""

    __slots__ = ("_team", "_robot")

    def __init__(self, team: TeamCopy, robot: str) -> None:
        self._team, self._robot = team, robot

    def __contains__(self, cell: object) -> bool:
        return self._team.walked_by_others(cell, self._robot)  # type: ignore[arg-type]
