"""The search task's board: the team map, plus what the team's light sensors have told it.

On top of the mapping board (the team map the robots navigate by), every robot shares:

* ``searched/<tx>/<ty>``: the cells its light sensors have covered and found dark, as
  16 row bitmasks per 16 x 16 tile (bit ``i`` of row ``j`` is cell
  ``(16 tx + i, 16 ty + j)``);
* ``sighting/<k>``: a light it saw, ``[x, y, confidence, status, of]``: the cell it
  estimates the light comes from, how bright (0..1 of a target on the robot's own cell),
  ``open``, ``confirmed``, ``dismissed`` (no target there) or ``yielded`` (a nearer
  teammate is homing in on the same light), and the sighting of a lost teammate it took
  over (``"r2/3"``; ``""`` for its own);
* ``found/<k>``: a target it confirmed, ``[x, y, step]`` (its cycle when it did);
* ``claim``: the cell it is heading for, exploring or homing in, or ``None``;
* ``estimate``: where this cycle's light says a target is, ``[x, y, cells away]``, or ``None``.

The board derives from these entries what the behaviors ask: the team's searched cells,
everyone's sightings and found targets, who claims what. A teammate's entry that does not
have its path's shape is rejected before it is stored (:data:`SEARCH_PATHS`; the map's
paths are the mapping task's).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterator

from collective.blackboard import Entry
from collective.grid import DEFAULT_BOUND, EMPTY, FULL, TILE
from collective.mapping.board import SCHEMA as MAPPING_SCHEMA
from collective.mapping.board import MappingBoard, MappingConfig
from collective.mapping.rays import SonarMargin
from collective.task import BoardPath, RobotSetup, Schema

Cell = tuple[int, int]
STATUSES = ("open", "confirmed", "dismissed", "yielded")
#: Light sightings a robot may have at once; beyond it the oldest closed ones are forgotten.
#: (Bounded, so a robot fooled by flickering light cannot fill its teammates' boards.)
SIGHTINGS_KEPT = 64


def _is_cell(v: Any, bound: int = DEFAULT_BOUND) -> bool:
    return type(v) is int and abs(v) <= bound


def _is_rows(v: Any) -> str | None:
    if isinstance(v, list) and len(v) == TILE and all(type(r) is int and 0 <= r < 1 << TILE for r in v):
        return None
    return f"not {TILE} row bitmasks of {TILE} bits"


def _is_sighting(v: Any) -> str | None:
    if isinstance(v, list) and len(v) == 5 and _is_cell(v[0]) and _is_cell(v[1]) \
            and isinstance(v[2], (int, float)) and not isinstance(v[2], bool) and 0 <= v[2] <= 1 \
            and v[3] in STATUSES and isinstance(v[4], str) and len(v[4]) <= 64:
        return None
    return f"{v!r} is not [x, y, confidence 0..1, {'|'.join(STATUSES)}, of]"


def _is_found(v: Any) -> str | None:
    if isinstance(v, list) and len(v) == 3 and _is_cell(v[0]) and _is_cell(v[1]) and type(v[2]) is int \
            and v[2] >= 0:
        return None
    return f"{v!r} is not [x, y, step]"


def _is_claim(v: Any) -> str | None:
    if v is None or (isinstance(v, list) and len(v) == 2 and _is_cell(v[0]) and _is_cell(v[1])):
        return None
    return f"{v!r} is not [x, y] or None"


def _is_estimate(v: Any) -> str | None:
    if v is None or (isinstance(v, list) and len(v) == 3 and _is_cell(v[0]) and _is_cell(v[1])
                     and isinstance(v[2], (int, float)) and not isinstance(v[2], bool) and v[2] >= 0):
        return None
    return f"{v!r} is not [x, y, cells away] or None"


#: The search task's own board paths.
SEARCH_PATHS = Schema((
    BoardPath("searched/*/*", "cells this robot's light sensors covered and found dark (row bitmasks)", _is_rows),
    BoardPath("sighting/*", "a light seen: [x, y, confidence, open|confirmed|dismissed|yielded, of]", _is_sighting),
    BoardPath("found/*", "a target this robot confirmed: [x, y, its step]", _is_found),
    BoardPath("claim", "the cell this robot is heading for (exploring or homing in)", _is_claim),
    BoardPath("estimate", "where this cycle's light says a target is: [x, y, cells away]", _is_estimate),
))
#: Every path of a search robot's board besides the runtime's: the search's, then the mapping task's.
# The search's own declarations first: where both name a path (claim), the search's holds.
SCHEMA = SEARCH_PATHS + MAPPING_SCHEMA


@dataclass
class Sighting:
    """One robot's sighting of a light."""

    owner: str
    key: int
    cell: Cell
    confidence: float
    status: str = "open"
    of: str = ""

    @property
    def id(self) -> str:
        return f"{self.owner}/{self.key}"

    def to_wire(self) -> list[object]:
        return [self.cell[0], self.cell[1], round(self.confidence, 3), self.status, self.of]


@dataclass(frozen=True)
class Found:
    """A target a robot confirmed, and at which of its cycles."""

    owner: str
    cell: Cell
    step: int


@dataclass(frozen=True)
class Estimate:
    """Where one cycle's light readings put a target: a cell, how far, how bright (0..1)."""

    cell: Cell
    distance: float
    confidence: float
    #: All four sides lit alike: the light is on the robot's own cell.
    on_cell: bool = False
    #: One target, and only one, explains the readings (:func:`collective.search.sensing.locate`).
    clean: bool = False


def chebyshev(a: Cell, b: Cell) -> int:
    """How many king's moves apart ``a`` and ``b`` are: sightings this close are one light."""
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]))


class Searched:
    """Cells the team's light sensors have covered: this robot's (published by tile) and everyone's."""

    def __init__(self) -> None:
        self.team: set[Cell] = set()
        self.own: dict[Cell, list[int]] = {}  # tile -> row bitmasks
        self._dirty: set[Cell] = set()

    def __contains__(self, cell: Cell) -> bool:
        return cell in self.team

    def __len__(self) -> int:
        return len(self.team)

    def mark(self, cell: Cell) -> None:
        """This robot covered ``cell``."""
        self.team.add(cell)
        x, y = cell
        tile = (x // TILE, y // TILE)
        rows = self.own.setdefault(tile, [0] * TILE)
        rows[y % TILE] |= 1 << (x % TILE)
        self._dirty.add(tile)

    def take(self, tx: int, ty: int, rows: list[int], own: bool = False) -> None:
        """A tile of a teammate's (or, recovering, this robot's own) searched cells."""
        for j, row in enumerate(rows):
            for i in range(TILE):
                if row >> i & 1:
                    self.team.add((tx * TILE + i, ty * TILE + j))
        if own:
            self.own[(tx, ty)] = list(rows)

    def publish(self) -> Iterator[tuple[str, list[int]]]:
        """The paths and values of own tiles changed since the last call."""
        for tile in sorted(self._dirty):
            yield f"searched/{tile[0]}/{tile[1]}", list(self.own[tile])
        self._dirty.clear()


def tile_of(path: str) -> Cell | None:
    """``(tx, ty)`` of a ``searched/<tx>/<ty>`` path, or ``None``."""
    parts = path.split("/")
    if len(parts) != 3 or parts[0] != "searched":
        return None
    try:
        tx, ty = int(parts[1]), int(parts[2])
    except ValueError:
        return None
    return (tx, ty) if max(abs(tx), abs(ty)) * TILE <= DEFAULT_BOUND else None


def _key(path: str, section: str) -> int | None:
    head, _, tail = path.partition("/")
    return int(tail) if head == section and tail.isdigit() else None


class SearchBoard(MappingBoard):
    """The mapping board plus searched cells, sightings, found targets and claims."""

    #: What teammates say that this board derives knowledge from, besides the map's tiles
    #: (the team copy's): the search's own paths (a board hears only what it watches).
    watched = ("searched/", "sighting/", "found/", "claim", "estimate")

    def __init__(self, setup: RobotSetup) -> None:
        self.light_range = setup.body.light_range_cells
        self.searched = Searched()
        self.sightings: dict[str, Sighting] = {}
        self.found: dict[str, Found] = {}
        self._next_sighting = self._next_found = 0
        #: This robot's cycles so far (found targets carry the cycle they were found in).
        self.steps = 0
        #: This cycle's light: the excess over each side's baseline (known targets taken
        #: out), and where it puts a target (``None``: nothing unexplained in sight).
        self.excess: dict[str, float] = {}
        self.estimate: Estimate | None = None
        #: The own sighting this robot is homing in on; the last few strong estimates:
        #: (this robot's step, its cell, the estimate).
        self.pursuit: str | None = None
        self.strong: list[tuple[int, Cell, Estimate]] = []
        #: Own sightings dismissed or yielded, and at which step (recent ones are not sighted
        #: again at once).
        self.dismissed: list[tuple[Sighting, int]] = []
        #: Cycles in a row the pursued light's cell was in sight and dark, and cycles spent on it.
        self.dark = 0
        self.pursuit_steps = 0
        #: Set by exploration when nothing reachable is left unsearched.
        self.exhausted = False
        #: Cycles in a row a teammate has stood in this robot's way.
        self.waits = 0
        config = MappingConfig(setup.robot, list(setup.members), setup.start, setup.body.cell_inches,
                               setup.body.sonar_range_inches, sonar_margin=SonarMargin.of(setup.body))
        kwargs = {} if setup.clock is None else {"clock": setup.clock}
        super().__init__(config, recovered=setup.recovered, options=setup.options, schema=SEARCH_PATHS,
                         body=setup.body, shared=setup.shared, **kwargs)

    # -- entries ------------------------------------------------------------------------------
    def on_entry(self, e: Entry) -> None:
        super().on_entry(e)
        self._take(e, own=False)

    def recover(self, e: Entry) -> None:
        """Take back this robot's searched cells, sightings and found targets after a restart."""
        super().recover(e)
        self._take(e, own=True)

    def _take(self, e: Entry, own: bool) -> None:
        if e.deleted:
            return
        tile = tile_of(e.path)
        if tile is not None:
            self.searched.take(*tile, e.value, own)
            return
        k = _key(e.path, "sighting")
        if k is not None:
            x, y, confidence, status, of = e.value
            self.sightings[f"{e.owner}/{k}"] = Sighting(e.owner, k, (x, y), float(confidence), status, of)
            if own:
                self._next_sighting = max(self._next_sighting, k + 1)
            return
        k = _key(e.path, "found")
        if k is not None:
            x, y, at = e.value
            self.found[f"{e.owner}/{k}"] = Found(e.owner, (x, y), at)
            if own:
                self._next_found = max(self._next_found, k + 1)
                self.steps = max(self.steps, at)

    def publish(self) -> int:
        """Put the map tiles and searched tiles this robot changed on its board; returns how many."""
        count = super().publish()
        for path, rows in self.searched.publish():
            self.blackboard.put(path, rows, "light")
            count += 1
        return count

    # -- own writes ---------------------------------------------------------------------------
    def post_sighting(self, cell: Cell, confidence: float, of: str = "", writer: str = "light") -> Sighting:
        """A new own sighting, open."""
        s = Sighting(self.robot, self._next_sighting, cell, min(1.0, confidence), "open", of)
        self._next_sighting += 1
        self.sightings[s.id] = s
        self.blackboard.put(f"sighting/{s.key}", s.to_wire(), writer)
        self._forget_old_sightings()
        return s

    def update_sighting(self, s: Sighting, writer: str, cell: Cell | None = None,
                        confidence: float | None = None, status: str | None = None) -> None:
        """Change an own sighting (a better estimate, or its end)."""
        if s.owner != self.robot:
            raise ValueError(f"{self.robot} cannot change {s.id}: only its owner can")
        changed = Sighting(s.owner, s.key, cell or s.cell,
                           s.confidence if confidence is None else min(1.0, confidence), status or s.status, s.of)
        if changed != s:
            self.sightings[s.id] = changed
            self.blackboard.put(f"sighting/{s.key}", changed.to_wire(), writer)

    def _forget_old_sightings(self) -> None:
        mine = sorted((s for s in self.sightings.values() if s.owner == self.robot), key=lambda s: s.key)
        for s in mine[:max(0, len(mine) - SIGHTINGS_KEPT)]:
            if s.status != "open":
                del self.sightings[s.id]
                self.blackboard.take(f"sighting/{s.key}", "light")

    def confirm(self, cell: Cell, writer: str) -> Found:
        """This robot has confirmed a target at ``cell``."""
        found = Found(self.robot, cell, self.steps)
        self.found[f"{self.robot}/{self._next_found}"] = found
        self.blackboard.put(f"found/{self._next_found}", [cell[0], cell[1], self.steps], writer)
        self._next_found += 1
        return found

    def set_claim(self, cell: Cell | None, writer: str) -> None:
        self.blackboard.update("claim", None if cell is None else [cell[0], cell[1]], writer)

    def end_pursuit(self, status: str, writer: str) -> None:
        """Close the sighting being homed in on (``confirmed``, ``dismissed`` or ``yielded``) and stop homing."""
        s = self.sightings.get(self.pursuit or "")
        if s is not None:
            self.update_sighting(s, writer, status=status)
            if status in ("dismissed", "yielded"):
                self.dismissed = [*self.dismissed[-7:], (self.sightings[s.id], self.steps)]
        self.pursuit, self.strong, self.dark, self.pursuit_steps = None, [], 0, 0
        self.set_claim(None, writer)

    # -- questions behaviors ask ----------------------------------------------------------------
    def target_cells(self) -> list[Cell]:
        """The team's confirmed targets, one cell each (confirmations within a cell of an
        earlier one are the same target seen twice)."""
        cells: list[Cell] = []
        for f in sorted(self.found.values(), key=lambda f: (f.step, f.owner)):
            if all(chebyshev(f.cell, c) > 1 for c in cells):
                cells.append(f.cell)
        return cells

    def alive(self, robot: str) -> bool:
        """Whether ``robot`` is this one or a live teammate that is still working."""
        return robot == self.robot or (robot in self.teammates() and robot not in self.stopped_teammates())

    def closed_ids(self) -> set[str]:
        """Sightings somebody took over (a lost teammate's, adopted by another robot)."""
        return {s.of for s in self.sightings.values() if s.of}

    def open_sightings(self) -> list[Sighting]:
        """Sightings nobody has settled: open, not taken over, not explained by a found target."""
        closed = self.closed_ids()
        targets = self.target_cells()
        return [s for s in self.sightings.values()
                if s.status == "open" and s.id not in closed and all(chebyshev(s.cell, t) > 1 for t in targets)]

    def claims(self) -> dict[str, Cell]:
        """What each live, working teammate has claimed."""
        out = {}
        for r in self.teammates():
            v = self.blackboard.read("claim", owner=r)
            if isinstance(v, list) and self.alive(r):
                out[r] = (v[0], v[1])
        return out

    def light_blocked(self, x: int, y: int) -> bool:
        """Whether the map says a wall stops light at ``(x, y)``."""
        return self.map.view.get(x, y) == FULL

    def not_clear(self, x: int, y: int) -> bool:
        """Whether ``(x, y)`` is anything but known-empty (light through it is not certain)."""
        return self.map.view.get(x, y) != EMPTY

    @property
    def search_radius(self) -> int:
        """How far (cells) a dark reading rules out a target, whatever the angle
        (:mod:`collective.search.sensing`)."""
        return max(1, self.light_range - 1)
