"""What the boards of one process know of their team alike: where each robot stands and
which cells each has stood on.

A robot's board derives these from its teammates' ``pose`` and ``track/<k>`` entries.
A robot alone in its process keeps its own copy, fed by its board as entries arrive.
When one process hosts a whole team (``--transport local``), every board would derive
the same from the same entries, so the boards share one copy, which the team feeds once
per publication (README, "A team in one process"). A shared copy holds every robot's
published state, each reader's own included: readers leave themselves out
(:meth:`TeamCopy.walked_by_others`, :meth:`~collective.taskboard.TaskBoard.teammates`).
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Generic, TypeVar

from collective.blackboard import Entry
from collective.heading import Heading

if TYPE_CHECKING:
    from collective.task import Cell, Pose

_HEADINGS = tuple(Heading)
T = TypeVar("T")


class Cursor:
    """A reader's place in a :class:`Log`."""

    __slots__ = ("at", "__weakref__")

    def __init__(self, at: int) -> None:
        self.at = at


class Log(Generic[T]):
    """Records in the order they came, read by several readers at their own pace; once
    they are many, what every reader has passed is let go (a reader gone is no reader)."""

    #: Once more than twice this many records are held, what every reader has read goes.
    KEPT: ClassVar[int] = 4096

    def __init__(self) -> None:
        self.items: list[T] = []
        #: The position of ``items[0]``: records before it are gone.
        self.start = 0
        self._cursors: weakref.WeakSet[Cursor] = weakref.WeakSet()

    @property
    def end(self) -> int:
        return self.start + len(self.items)

    def cursor(self) -> Cursor:
        """A new reader's place, at the oldest record kept (``start``: if that is not 0,
        the reader has missed some and must start from what the records describe)."""
        c = Cursor(self.start)
        self._cursors.add(c)
        return c

    def append(self, item: T) -> None:
        self.items.append(item)
        if len(self.items) > 2 * self.KEPT:
            low = min((c.at for c in self._cursors), default=self.end)
            if low > self.start:
                del self.items[:low - self.start]
                self.start = low

    def read(self, c: Cursor) -> list[T]:
        """What the reader at ``c`` has not read yet; it has now."""
        news = self.items[c.at - self.start:]
        c.at = self.end
        return news


class TeamCopy:
    """Every robot's pose and walked cells, as heard from its entries."""

    #: The entry paths (prefixes) a copy derives knowledge from.
    paths: ClassVar[tuple[str, ...]] = ("pose", "track/")

    def __init__(self) -> None:
        #: Where each robot stands (a reader's own pose is its own to keep current).
        self.poses: dict[str, Pose] = {}
        #: Bumped whenever a pose changes: readers derive their teammates again then.
        self.moves = 0
        #: Who stands on each cell, in the order they came (``poses`` by cell).
        self.at: dict[Cell, list[str]] = {}
        self._walker: dict[Cell, str] = {}  # the first robot heard on each cell
        self._crossed: set[Cell] = set()  # cells two robots or more have stood on
        # Each robot's track chunk as last heard: a chunk only grows, so what is new in the
        # next version is its tail.
        self._chunks: dict[tuple[str, str], list[int]] = {}

    def take(self, e: Entry) -> None:
        """Take in a validated entry, if it is one the copy derives from. Each version comes
        once, and newer than the one before: a board feeds what it stores, and a team in
        one process each publication's new entries."""
        if not e.deleted and e.path.startswith(self.paths):
            self.derive(e)

    def derive(self, e: Entry) -> None:
        """What a new entry under :attr:`paths` teaches (a subclass adds its own paths)."""
        if e.path == "pose":
            x, y, h = e.value
            self.place(e.owner, (x, y, _HEADINGS[h]))
        elif e.path.startswith("track/"):
            value: Any = e.value if isinstance(e.value, list) else []
            before = self._chunks.get((e.owner, e.path), [])
            self._chunks[(e.owner, e.path)] = value
            for cell in track_cells(value[len(before):] if value[:len(before)] == before else value):
                self.stood(e.owner, cell)

    def place(self, robot: str, pose: Pose) -> None:
        """``robot`` stands at ``pose`` now."""
        before = self.poses.get(robot)
        self.poses[robot] = pose
        self.moves += 1
        if before is None or before[:2] != pose[:2]:
            if before is not None:
                left = self.at[before[:2]]
                left.remove(robot)
                if not left:
                    del self.at[before[:2]]
            self.at.setdefault(pose[:2], []).append(robot)

    def stood(self, robot: str, cell: Cell) -> None:
        """``robot`` has stood on ``cell`` (a robot's track holds each of its cells once)."""
        if self._walker.setdefault(cell, robot) != robot:
            self._crossed.add(cell)

    def walked_by_others(self, cell: Cell, robot: str) -> bool:
        """Whether a robot other than ``robot`` has stood on ``cell``."""
        first = self._walker.get(cell)
        return first is not None and (first != robot or cell in self._crossed)


def track_cells(value: Any) -> list[Cell]:
    """The cells of a ``track/<k>`` value (``[x0, y0, x1, y1, ...]``)."""
    return list(zip(value[::2], value[1::2])) if isinstance(value, list) else []


class Shared:
    """What the boards of one process share (``--transport local``: a whole team): the
    team copy, made by the first board and fed by the process once per publication."""

    def __init__(self) -> None:
        self.team: TeamCopy | None = None

    def copy(self, make: Callable[[], TeamCopy]) -> TeamCopy:
        """The process's team copy, made with ``make`` by the first board that asks."""
        if self.team is None:
            self.team = make()
        return self.team


def team_copy(shared: Shared | None, make: Callable[[], TeamCopy]) -> TeamCopy:
    """A board's team copy: the process's when it shares one, else one of its own."""
    return make() if shared is None else shared.copy(make)
