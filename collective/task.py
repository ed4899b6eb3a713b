"""The task API: everything a user needs to give the collective a job.

The runtime (robot processes, the simulated teams, the world process, the observer,
``watch``, ``map`` and the report) knows no task. A task is a small package that says:

* its **name** and its **options** (:class:`Option`, with defaults; they come from the
  command line as ``--<name>`` and from the robot TOML's ``[task]`` table);
* its **board schema** (:class:`Schema`): the paths it writes and reads, and how a
  teammate's entry on each is validated before it is stored;
* how to **build** one robot: its board (a :class:`~collective.taskboard.TaskBoard`)
  and its control :class:`~collective.arbiter.Cycle` of behaviors and managers, from a
  body, the team and the options (:meth:`Task.build`);
* when a robot is **done** (:meth:`Task.done`), which the runtime writes on the board;
* the **figures** it adds to the JSON report, and optionally what it **draws** on the
  PNG and the ``collective watch`` map (:meth:`Task.figures`, :meth:`Task.draw`).

Tasks are found by name through the entry-point group ``collective.tasks``, or as
``package.module:attr`` (see :mod:`collective.tasks`). The README's "Write your own
task" section walks through a complete example.

Conventions a task relies on:

* Cells are ``(x, y)`` in the team's frame: x grows east, y grows south (north is
  ``y - 1``). ``Heading`` (``NORTH``, ``EAST``, ``SOUTH``, ``WEST``) has ``dx``/``dy``,
  ``right()``, ``left()`` and ``relative(side)``; ``step(cell, heading)`` is the
  neighbouring cell. ``SIDES`` are the body's ``front``, ``right``, ``back``, ``left``.
* A board is written with ``board.blackboard.put(path, value, writer)`` (replace),
  ``update`` (only if changed), ``take`` (remove and return) and read with ``read(path,
  owner=None)``. Values must be msgpack-able (numbers, strings, lists, maps, bytes).
* The body only moves; the task's actuator tells the board where the robot now is with
  ``board.set_pose(x, y, heading)`` after a motion that succeeded. ``forward(None)`` is a
  dead-reckoned step; ``forward("front")`` measures it on the front sonar.
* Attention is a number of 0 or more; when every behavior rates 0 nobody acts that cycle.
* A robot runs cycles until :meth:`Task.done` gives a reason; it is asked again while
  the robot waits, and a robot whose ``done`` turns ``None`` again works again.
* ``team/alive`` (and so :meth:`~collective.taskboard.TaskBoard.teammates`) holds the
  teammates this robot has heard alive: a robot starting waits briefly for all of them,
  but a done rule about "everyone" should look at ``board.members`` too, and at
  :meth:`~collective.taskboard.TaskBoard.alive_mates` (who is alive, pose heard or not).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Iterable, Mapping, Protocol, Sequence, runtime_checkable

from collective.arbiter import Arbiter, Cycle
from collective.behavior import Behavior, Manager
from collective.blackboard import Blackboard, Entry
from collective.body import Body, BodyError, BodySpec
from collective.heading import SIDES, Heading, step
from collective.teamcopy import Shared

if TYPE_CHECKING:  # numpy loads where a drawing is made: declaring a task stays light
    import numpy as np

__all__ = ["Behavior", "Manager", "Cycle", "Arbiter", "Body", "BodyError", "BodySpec", "Option", "OptionError",
           "BoardPath", "Schema", "CORE_SCHEMA", "core_schema", "RobotSetup", "TaskRobot", "TeamView", "Drawing", "Task",
           "BaseTask", "Board", "Pose", "Cell", "TRACK_CHUNK", "resolve_options", "Heading", "SIDES", "step"]

Pose = tuple[int, int, Heading]
Cell = tuple[int, int]
OptionValue = bool | int | float | str


class OptionError(ValueError):
    """A task option that the task does not declare, or a value it cannot take."""


#: What an option's value must be, by its default's type, in words.
_KINDS: dict[type, str] = {bool: "true or false", int: "a whole number", float: "a number", str: "a string"}


@dataclass(frozen=True)
class Option:
    """One task option. Its type is its default's; ``choices`` limits a string option,
    ``minimum`` a number, and ``check`` anything (it says why a value will not do, or
    ``None``): a value they refuse is refused where it is given, on the command line or
    in a robot's TOML, before any robot starts."""

    name: str
    default: OptionValue
    help: str = ""
    choices: tuple[str, ...] = ()
    minimum: float | None = None
    check: Callable[[Any], str | None] | None = None

    def __post_init__(self) -> None:
        # Said where the task declares it: the command line and a robot's TOML could only
        # hand such an option a string.
        if not isinstance(self.default, (bool, int, float, str)):  # subclasses too (a StrEnum, say)
            raise TypeError(f"option {self.name}: its default {self.default!r} is a {type(self.default).__name__}; "
                            f"an option's default is a bool, an int, a float or a str")

    def convert(self, value: object) -> OptionValue:
        """``value`` (a CLI string, or a TOML value) as this option's type; raises :class:`OptionError`."""
        d = self.default  # of one of the four kinds, or a subclass of one (an IntEnum converts as an int)
        kind = bool if isinstance(d, bool) else int if isinstance(d, int) else float if isinstance(d, float) else str
        try:
            if kind is bool:
                if isinstance(value, str):
                    if value.lower() not in ("true", "false", "1", "0", "yes", "no"):
                        raise ValueError(value)
                    out: OptionValue = value.lower() in ("true", "1", "yes")
                elif isinstance(value, bool):
                    out = value
                else:
                    raise ValueError(value)
            elif kind is int:
                if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                    raise ValueError(value)
                out = int(value)  # type: ignore[arg-type]
            elif kind is float:
                if isinstance(value, bool):
                    raise ValueError(value)
                out = float(value)  # type: ignore[arg-type]
            else:
                if not isinstance(value, str):
                    raise ValueError(value)
                out = value
        except (TypeError, ValueError):
            raise OptionError(f"option {self.name}: {value!r} is not {_KINDS.get(kind, kind.__name__)}") from None
        if self.choices and out not in self.choices:
            raise OptionError(f"option {self.name}: {out!r} is not one of {', '.join(self.choices)}")
        if self.minimum is not None and not isinstance(out, (bool, str)) and out < self.minimum:
            raise OptionError(f"option {self.name}: {out!r} is less than {self.minimum:g}")
        why = self.check(out) if self.check is not None else None
        if why is not None:
            raise OptionError(f"option {self.name}: {out!r}: {why}")
        return out


def resolve_options(declared: Sequence[Option], given: Mapping[str, object], task: str) -> dict[str, OptionValue]:
    """Every declared option's value: ``given`` (converted) over the defaults.

    Raises :class:`OptionError` for an option ``task`` does not declare.
    """
    by_name = {o.name: o for o in declared}
    unknown = sorted(set(given) - set(by_name))
    if unknown:
        known = ", ".join(sorted(by_name)) or "none"
        raise OptionError(f"task {task!r} has no option {', '.join(unknown)} (its options: {known})")
    return {name: (o.convert(given[name]) if name in given else o.default) for name, o in by_name.items()}


# -- the board's schema ----------------------------------------------------------------------
#: Why an entry on a path no declaration covers is refused.
UNDECLARED = "no path of this task's schema covers it"
Checker = Callable[[Any], "str | None"]
#: How many looked-up paths a schema remembers.
SCHEMA_MEMO = 4096


@dataclass(frozen=True)
class BoardPath:
    """A board path a task uses. ``pattern`` has ``/``-separated segments; ``*`` matches
    one segment and a final ``**`` any number. ``check`` says why a teammate's value is
    unusable (``None`` when fine); without one, any value is taken."""

    pattern: str
    doc: str
    check: Checker | None = None

    def matches(self, path: str) -> bool:
        want, got = self.pattern.split("/"), path.split("/")
        if "*" not in self.pattern:
            return path == self.pattern
        if want[-1] == "**":
            return len(got) >= len(want) - 1 and all(w in ("*", g) for w, g in zip(want[:-1], got))
        return len(want) == len(got) and all(w in ("*", g) for w, g in zip(want, got))


@dataclass(frozen=True)
class Schema:
    """The paths of a board. A teammate's entry on a path nobody declared is rejected."""

    paths: tuple[BoardPath, ...] = ()
    # Paths looked up before: every entry a board takes in is checked, and a team writes
    # the same few dozen paths over and over. Bounded (a rogue peer may send many).
    _found: dict[str, BoardPath | None] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __add__(self, other: Schema) -> Schema:
        return Schema(self.paths + other.paths)

    def owner(self, path: str) -> BoardPath | None:
        """The declaration that covers ``path`` (the first that matches)."""
        try:
            return self._found[path]
        except KeyError:
            pass
        found = next((p for p in self.paths if p.matches(path)), None)
        if len(self._found) >= SCHEMA_MEMO:
            self._found.clear()
        self._found[path] = found
        return found

    def check(self, entry: Entry) -> str | None:
        """Why ``entry`` must not be stored, or ``None``. Tombstones pass when the path is declared."""
        declared = self.owner(entry.path)
        if declared is None:
            return f"{entry.owner}/{entry.path}: {UNDECLARED}"
        if entry.deleted or declared.check is None:
            return None
        why = declared.check(entry.value)
        return None if why is None else f"{entry.owner}/{entry.path}: {why}"


def _is_str(v: Any) -> str | None:
    return None if isinstance(v, str) else f"{v!r} is not a string"


def _is_number(v: Any) -> str | None:
    return None if isinstance(v, (int, float)) and not isinstance(v, bool) else f"{v!r} is not a number"


def _is_names(v: Any) -> str | None:
    return None if isinstance(v, list) and all(isinstance(i, str) for i in v) else f"{v!r} is not a list of names"


def is_pose(v: Any, bound: int = 1 << 20) -> str | None:
    """Why ``v`` is not a ``[x, y, heading]`` pose within ``±bound`` (``None`` if it is)."""
    if isinstance(v, list) and len(v) == 3 and all(type(i) is int for i in v) and 0 <= v[2] <= 3 \
            and max(abs(v[0]), abs(v[1])) <= bound:
        return None
    return f"{v!r} is not [x, y, heading] within ±{bound}"


_INT_ONLY = frozenset({int})
#: Cells per ``track/<k>`` entry: bounded, so one move re-publishes at most this much.
TRACK_CHUNK = 32


def is_track(v: Any, bound: int = 1 << 20) -> str | None:
    """Why ``v`` is not a flat ``[x0, y0, x1, y1, ...]`` list of at most :data:`TRACK_CHUNK` cells."""
    # set/map/max run in C: a chunk of 64 numbers is checked on every move of every teammate.
    if isinstance(v, list) and len(v) % 2 == 0 and len(v) <= 2 * TRACK_CHUNK \
            and (not v or (set(map(type, v)) == _INT_ONLY and max(v) <= bound and min(v) >= -bound)):
        return None
    return f"not a flat list of at most {TRACK_CHUNK} cells within ±{bound}"


def core_schema(bound: int = 1 << 20) -> Schema:
    """The paths the runtime itself writes on every robot's board, whatever the task; a
    pose's and a track's cells must lie within ``±bound`` (a board's map bound)."""
    return Schema((
        BoardPath("pose", "where the robot believes it is: [x, y, heading]", lambda v: is_pose(v, bound)),
        BoardPath("track/*", "the cells it has stood on, first visits in order, in chunks",
                  lambda v: is_track(v, bound)),
        BoardPath("winner", "the behavior the arbiter chose this cycle (or none)",
                  lambda v: None if v is None or isinstance(v, str) else f"{v!r} is not a name"),
        BoardPath("attention/*", "each rated behavior's attention this cycle", _is_number),
        BoardPath("done", "why the robot has finished its task (absent while it works)", _is_str),
        BoardPath("fault", "a body or task failure the robot could not recover from", _is_str),
        BoardPath("team/alive", "the teammates this robot's process sees alive", _is_names),
    ))


#: The runtime's own paths, within the widest bound (a board narrows it to its map's).
CORE_SCHEMA = core_schema()


# -- building a robot ------------------------------------------------------------------------
@dataclass
class RobotSetup:
    """What a task is given to build one robot."""

    robot: str
    members: list[str]
    start: Pose
    body: BodySpec = field(default_factory=BodySpec)
    options: dict[str, OptionValue] = field(default_factory=dict)
    clock: Callable[[], float] | None = None
    #: This robot's own entries from a previous life (a restarted process), to take back.
    recovered: list[Entry] = field(default_factory=list)
    #: What the boards of this robot's process share, when it hosts the whole team (see
    #: :class:`~collective.teamcopy.Shared`); ``None``: the board is alone.
    shared: Shared | None = None


@runtime_checkable
class Board(Protocol):
    """What the runtime needs of a task's board (:class:`~collective.taskboard.TaskBoard` has it)."""

    blackboard: Blackboard

    @property
    def pose(self) -> Pose: ...

    def publish(self) -> int:
        """Put what the cycle derived (map tiles, say) on the blackboard; returns how many entries."""
        ...


@dataclass
class TaskRobot:
    """One robot of a task: its board and its control cycle."""

    board: Any
    cycle: Cycle[Any]


# -- what a run shows ------------------------------------------------------------------------
@dataclass
class TeamView:
    """A team as the report and the pictures see it: every robot's own entries, and the world
    when it is known (a simulation) or ``None`` (a live team watched from outside)."""

    members: list[str]
    #: Each robot's own entries, as the team holds them (newest version of each path).
    entries: dict[str, list[Entry]]
    #: The simulated world (:class:`collective.sim.world.World`), for ground truth, or ``None``.
    world: Any = None
    starts: list[Pose] = field(default_factory=list)
    #: The task's options the team runs with, defaults included (``{}`` when not known: a
    #: recording, a team watched from outside).
    options: dict[str, Any] = field(default_factory=dict)

    def own(self, robot: str, prefix: str = "") -> list[Entry]:
        """``robot``'s live (not deleted) entries whose path starts with ``prefix``."""
        return [e for e in self.entries.get(robot, ()) if not e.deleted and e.path.startswith(prefix)]

    def value(self, robot: str, path: str, default: Any = None) -> Any:
        for e in self.entries.get(robot, ()):
            if e.path == path and not e.deleted:
                return e.value
        return default

    @classmethod
    def of(cls, members: list[str], entries: Iterable[Entry], world: Any = None,
           starts: Sequence[Pose] = (), options: dict[str, Any] | None = None) -> TeamView:
        """A view from any pile of entries (a merged board's snapshot, a recording's)."""
        by_owner: dict[str, dict[str, Entry]] = {}
        for e in entries:
            held = by_owner.setdefault(e.owner, {})
            if e.path not in held or held[e.path].seq < e.seq:
                held[e.path] = e
        return cls(list(members), {o: list(h.values()) for o, h in by_owner.items()}, world, list(starts),
                   dict(options or {}))


@dataclass
class Drawing:
    """What a task draws, in team coordinates: the cells it knows, an int8 array of
    ``UNKNOWN``/``EMPTY``/``FULL`` whose ``[0, 0]`` is team cell ``origin`` (``None``: the
    world's walls when the world is known), and labelled marks (legend label -> cells)."""

    cells: np.ndarray | None = None
    origin: Cell = (0, 0)
    marks: dict[str, list[Cell]] = field(default_factory=dict)

    def window(self, x0: int, y0: int, w: int, h: int) -> np.ndarray:
        """The cells over the team-frame window at ``(x0, y0)``, unknown where not drawn."""
        import numpy as np

        from collective.grid import UNKNOWN

        out = np.full((h, w), UNKNOWN, dtype=np.int8)
        if self.cells is not None:
            ox, oy = self.origin
            dh, dw = self.cells.shape
            ax0, ay0, ax1, ay1 = max(ox, x0), max(oy, y0), min(ox + dw, x0 + w), min(oy + dh, y0 + h)
            if ax0 < ax1 and ay0 < ay1:
                out[ay0 - y0:ay1 - y0, ax0 - x0:ax1 - x0] = self.cells[ay0 - oy:ay1 - oy, ax0 - ox:ax1 - ox]
        return out


class Task(Protocol):
    """A team task. Subclass :class:`BaseTask` to get the optional parts."""

    name: str
    #: One line for ``--help`` and the list of known tasks.
    summary: str
    options: Sequence[Option]
    #: The task's own board paths (the runtime adds :data:`CORE_SCHEMA`).
    schema: Schema

    def build(self, setup: RobotSetup, body: Body, arbiter: Arbiter) -> TaskRobot:
        """One robot's board and cycle over ``body``; ``arbiter`` picks among its behaviors."""
        ...

    def done(self, board: Any) -> str | None:
        """Why this robot has finished (a short word, e.g. ``"explored"``), or ``None`` while it works."""
        ...

    def team_done(self, reasons: Sequence[str]) -> str:
        """How the team ended, from the reasons of the robots that finished."""
        ...

    def figures(self, view: TeamView) -> dict[str, object]:
        """What the task adds to the JSON report (numbers a person compares across runs)."""
        ...

    def progress(self, view: TeamView) -> str:
        """A few words for the progress line of a long run (e.g. ``coverage 41.0%``)."""
        ...

    def draw(self, view: TeamView) -> Drawing:
        """What the PNG and ``collective watch`` show besides robots and their tracks."""
        ...


def done_reason(task: Task, board: Any) -> str | None:
    """``task.done(board)``, checked where it is asked: a reason that is not a word would be
    refused by every teammate (the ``done`` entry is a string), so a robot that stopped on it
    would leave its team waiting for ever; it is a failure of the task's cycle instead."""
    reason = task.done(board)
    if reason is not None and not (isinstance(reason, str) and reason):
        raise TypeError(f"the task's done() returned {reason!r}: it must be a reason (a non-empty string) or None")
    return reason


class BaseTask:
    """Defaults for the optional parts of :class:`Task`."""

    name = "task"
    summary = ""
    options: Sequence[Option] = ()
    schema = Schema()

    def team_done(self, reasons: Sequence[str]) -> str:
        """The reason most robots gave (the first listed, on a tie)."""
        return max(dict.fromkeys(reasons), key=list(reasons).count) if reasons else "done"

    def figures(self, view: TeamView) -> dict[str, object]:
        return {}

    def progress(self, view: TeamView) -> str:
        return ""

    def draw(self, view: TeamView) -> Drawing:
        return Drawing()
