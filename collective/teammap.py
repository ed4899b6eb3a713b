"""The team's map: each robot's own layer plus the others', composed by a merge rule.

Each robot observes into its own layer; other robots' layers arrive as tiles on the
blackboard (``map/<tx>/<ty>``) and are kept in a :class:`TeamLayers`, the map's part of
the team copy (:mod:`collective.teamcopy`: one per process when a process hosts the
whole team, else each robot's own). The working view a robot plans on is the layers
composed cell by cell by a :class:`MergeRule`:

* ``MASTER_COPY`` (the thesis, the default): the robot's own layer first, then the
  others' in team order, each filling only cells still unknown — "do not add
  information that already exists".
* ``LATEST_OBSERVATION``: of the layers that know a cell, the one whose tile was
  observed most recently wins (own observations are always the newest when made).
"""

from __future__ import annotations

import time
from collections import deque
from enum import Enum
from typing import Callable, Sequence

import numpy as np

from collective.blackboard import Blackboard, Entry
from collective.grid import DEFAULT_BOUND, FULL, TILE, UNKNOWN, OccupancyGrid, Tile, TileError, run_box
from collective.teamcopy import Log, TeamCopy

MAP_SECTION = "map"
#: The prefix of every tile's path.
MAP_PREFIX = MAP_SECTION + "/"
#: The composition's record of which layer a cell comes from is int8: positions in the
#: order from here on are one value, and a tile from one of those is always composed afresh.
_FAR = 127
_UNKNOWN_TILE = np.full((TILE, TILE), UNKNOWN, dtype=np.int8)
#: A tile filled with each position, to compare and copy against.
_POSITIONS = [np.full((TILE, TILE), p, dtype=np.int8) for p in range(_FAR + 1)]
#: How many rejection reasons a map or board keeps (they are logged as they happen).
REJECTIONS_KEPT = 100
_RAY_PATTERNS: dict[tuple[int, bool], bytes] = {}


def _ray_pattern(empty: int, hit: bool) -> bytes:
    """The int8 bytes of a ray: ``empty`` zeros then, if ``hit``, a one."""
    key = (empty, hit)
    pattern = _RAY_PATTERNS.get(key)
    if pattern is None:
        pattern = _RAY_PATTERNS[key] = bytes(empty) + (b"\x01" if hit else b"")
    return pattern


#: Most cells a tile may change to be taken in cell by cell (TeamLayers._learn, TeamMap._compose).
_FEW_CHANGES = 24


def _changes(before: Tile, tile: Tile) -> list[tuple[int, int, int]] | None:
    """The cells (row, column, value) in which ``tile`` differs from ``before``, or ``None``
    when they are too many to take in one by one or one of them became unknown (a layer
    that forgets must be composed afresh)."""
    flat = np.flatnonzero(tile.cells != before.cells)
    if len(flat) > _FEW_CHANGES:
        return None
    values = tile.cells.ravel()[flat].tolist()
    if UNKNOWN in values:
        return None
    return [(int(k) // TILE, int(k) % TILE, v) for k, v in zip(flat.tolist(), values)]


#: Every cell of a tile, as (row, column).
_WHOLE_TILE = [(i, j) for i in range(TILE) for j in range(TILE)]


class MergeRule(Enum):
    """How layers that disagree about a cell are composed."""

    MASTER_COPY = "master-copy"
    LATEST_OBSERVATION = "latest"


def compose(layers: Sequence[np.ndarray]) -> np.ndarray:
    """Same-shaped layers composed, first known value wins (the master-copy order)."""
    out = np.full(layers[0].shape, UNKNOWN, dtype=np.int8)
    for layer in reversed(layers):
        np.copyto(out, layer, where=layer != UNKNOWN)
    return out


def tile_path(tx: int, ty: int) -> str:
    """The blackboard path of a map tile."""
    return f"{MAP_SECTION}/{tx}/{ty}"


def parse_tile_path(path: str) -> tuple[int, int] | None:
    """Tile coordinates from a ``map/<tx>/<ty>`` path, or ``None`` for other paths."""
    parts = path.split("/")
    if len(parts) != 3 or parts[0] != MAP_SECTION:
        return None
    try:
        return int(parts[1]), int(parts[2])
    except ValueError:
        return None


class TeamLayers(TeamCopy):
    """The team copy plus every robot's published map layer, composed.

    Under the master-copy rule the layers are composed here once, in team order
    (:attr:`merged`), and a robot's view is its own layer where it knows a cell and the
    composition elsewhere; a copy that holds the robot's own published layer too (one
    shared by a whole team) gives the same view, since a robot's published layer knows
    no cell its own layer does not. :attr:`changes` says which cells that may have
    changed, in order, for every reader to bring its view up to date once, whatever the
    team's size. Under the latest rule every reader composes a changed tile itself.
    """

    paths = TeamCopy.paths + (MAP_PREFIX,)

    def __init__(self, team: Sequence[str], rule: MergeRule = MergeRule.MASTER_COPY,
                 bound: int = DEFAULT_BOUND) -> None:
        super().__init__()
        self.rule = rule
        self.bound = bound
        #: The master-copy order: the team's, then robots not in it as they are heard.
        self.order = list(team)
        self.layers: dict[str, OccupancyGrid] = {}
        self.tile_time: dict[tuple[str, int, int], float] = {}
        #: Per tile, the robots whose layers hold it (composing a tile looks at those only).
        self.holders: dict[tuple[int, int], set[str]] = {}
        #: Per update, whose layer it was, the tile (tx, ty) and, under the master-copy
        #: rule, the cells (row, column) of it whose composition may have changed.
        self.changes: Log[tuple[str, int, int, list[tuple[int, int]]]] = Log()
        #: Every (robot, cell) a robot was heard standing on, in order (see TeamMap._take_in).
        self.walks: Log[tuple[str, tuple[int, int]]] = Log()
        # Per (robot, tx, ty), the tile last taken in: its layer holds exactly that.
        self._taken: dict[tuple[str, int, int], Tile] = {}
        # Per cell, the position in ``order`` of the layer ``merged`` takes it from (-1:
        # none; capped at _FAR): a new tile then updates the composition by itself, in a
        # few array operations whatever the team's size.
        self.merged = OccupancyGrid(bound)
        self._source = OccupancyGrid(bound)
        self._position = {r: i for i, r in enumerate(self.order)}

    def stood(self, robot: str, cell: tuple[int, int]) -> None:
        super().stood(robot, cell)
        self.walks.append((robot, cell))

    def derive(self, e: Entry) -> None:
        if e.path.startswith(MAP_PREFIX):
            # Checked before it was stored (the board's schema): decoded without checking
            # again, once for the whole process when its boards share the copy.
            self.add_tile(e.owner, Tile.from_checked(e.value), e.time)
        else:
            super().derive(e)

    def add_tile(self, owner: str, tile: Tile, observed: float) -> None:
        """Take in a robot's tile that has been validated already."""
        layer = self.layers.get(owner)
        if layer is None:
            layer = self.layers[owner] = OccupancyGrid(self.bound)
            if owner not in self._position:
                self.order.append(owner)
                self._position[owner] = len(self.order) - 1
        tx, ty = tile.tx, tile.ty
        key = (owner, tx, ty)
        self.tile_time[key] = observed
        before = self._taken.get(key)
        self._taken[key] = tile
        self.holders.setdefault((tx, ty), set()).add(owner)
        position = min(self._position[owner], _FAR)
        if before is not None and position < _FAR and self.rule is MergeRule.MASTER_COPY:
            changes = _changes(before, tile)
            if changes is not None and self._learn(owner, layer, position, changes, tx, ty):
                return
        x0, y0 = tx * TILE, ty * TILE
        box = (x0, y0, x0 + TILE - 1, y0 + TILE - 1)
        layer.region(*box)[...] = tile.cells  # a copy's layer is never published: no need to mark it
        if self.rule is not MergeRule.MASTER_COPY:
            self.changes.append((owner, tx, ty, _WHOLE_TILE))  # every reader composes it
        elif not self._update(owner, position, tile.cells, box):
            self._recompose(owner, tx, ty)

    def _learn(self, owner: str, layer: OccupancyGrid, position: int, changes: list[tuple[int, int, int]],
               tx: int, ty: int) -> bool:
        """Bring a few changed cells of a robot's tile (``position`` in the order; the tile
        held before is in ``layer``) into its layer and the composition, byte by byte:
        what :meth:`_update` does for those cells, without numpy's per-call overhead.
        ``False`` (nothing done) if a grid does not hold the tile yet."""
        spots = layer.tile_bytes(tx, ty), self.merged.tile_bytes(tx, ty), self._source.tile_bytes(tx, ty)
        if None in spots:
            return False
        (held, h0, hw), (merged, m0, mw), (source, s0, sw) = spots  # type: ignore[misc]
        if mw != sw:
            return False  # the composition and its sources always grow alike; if not, compose
        cells = []
        for i, j, value in changes:
            held[h0 + i * hw + j] = value
            k = i * mw + j
            # The supplier is none (255 unsigned), this layer or one after it: ours now.
            if source[s0 + k] >= position:
                merged[m0 + k] = value
                source[s0 + k] = position
                cells.append((i, j))
        if cells:
            self.changes.append((owner, tx, ty, cells))
        return True

    def _update(self, owner: str, position: int, cells: np.ndarray, box: tuple[int, int, int, int]) -> bool:
        """Bring a robot's new tile (its ``cells`` over ``box``; ``position`` in the order)
        into the composition by itself; ``False`` if the tile must be composed afresh.

        A layer only learns (a known cell never becomes unknown again), so the new tile
        changes exactly the cells it knows that are supplied by its own layer, by one
        after it in the order, or by none. A tile that forgets a cell it supplied is
        composed afresh.
        """
        if position >= _FAR:
            return False
        source = self._source.region(*box)
        mine = _POSITIONS[position]
        # Array against array throughout: a numpy scalar operand costs as much again.
        known = cells != _UNKNOWN_TILE
        if 1 in ((source == mine) > known).tobytes():
            return False  # it forgot a cell it supplied
        known &= source.view(np.uint8) >= mine.view(np.uint8)  # -1 (none) is 255 unsigned: last
        np.copyto(self.merged.region(*box), cells, where=known)
        np.copyto(source, mine, where=known)
        i, j = np.nonzero(known)
        if len(i):
            self.changes.append((owner, box[0] // TILE, box[1] // TILE, list(zip(i.tolist(), j.tolist()))))
        return True

    def _recompose(self, owner: str, tx: int, ty: int) -> None:
        """Compose one tile afresh from the layers, in team order (``owner``'s tile changed)."""
        x0, y0 = tx * TILE, ty * TILE
        box = (x0, y0, x0 + TILE - 1, y0 + TILE - 1)
        out, source = self.merged.region(*box), self._source.region(*box)
        out[...] = UNKNOWN
        source[...] = -1
        holders = self.holders.get((tx, ty), set())
        for r in (r for r in self.order if r in holders):  # each fills only what those before it left
            block = self.layers[r].block(tx, ty)
            if block is None:
                continue
            gaps = (out == UNKNOWN) & (block != UNKNOWN)
            out[gaps] = block[gaps]
            source[gaps] = min(self._position[r], _FAR)
        self.changes.append((owner, tx, ty, _WHOLE_TILE))


class TeamMap:
    """A robot's own layer and its composed view of the team's layers (a :class:`TeamLayers`)."""

    def __init__(self, owner: str, team: list[str], rule: MergeRule = MergeRule.MASTER_COPY,
                 bound: int = DEFAULT_BOUND, layers: TeamLayers | None = None,
                 clock: Callable[[], float] = time.time) -> None:
        """``team``: the robots, in order; ``layers``: the team's layers as this robot's
        process keeps them (shared with the process's other robots, by the same rule and
        bound), or ``None`` for a map of its own."""
        if layers is not None and (layers.rule, layers.bound) != (rule, bound):
            raise ValueError(f"the team's layers are composed by {layers.rule.value} within ±{layers.bound}, "
                             f"not {rule.value} within ±{bound}")
        self.owner = owner
        self.rule = rule
        self.bound = bound
        self.team_layers = layers if layers is not None else TeamLayers(team, rule, bound)
        self.own = OccupancyGrid(bound)
        self._view = OccupancyGrid(bound)
        self._clock = clock
        self._own_time: dict[tuple[int, int], float] = {}
        # Where this map is in the team's records of changes and walks: from the oldest
        # kept, so a map made after others were heard takes in what they said.
        self._changes = self.team_layers.changes.cursor()
        self._walks = self.team_layers.walks.cursor()
        if self._changes.at:  # some of the record is gone: compose what it described
            for tx, ty in list(self.team_layers.holders):
                self.recompose(tx, ty)
        # The latest reasons only: a rogue peer must not grow a robot's memory.
        self.rejected: deque[str] = deque(maxlen=REJECTIONS_KEPT)

    @property
    def view(self) -> OccupancyGrid:
        """The composed map this robot plans on, brought up to date with what the team has
        published since it was last looked at."""
        self._catch_up()
        return self._view

    @property
    def layers(self) -> dict[str, OccupancyGrid]:
        """Every layer: this robot's own, then the others' as published."""
        return {self.owner: self.own, **{r: g for r, g in self.team_layers.layers.items() if r != self.owner}}

    @property
    def order(self) -> list[str]:
        """The master-copy order: this robot first, then the team's."""
        return [self.owner] + [r for r in self.team_layers.order if r != self.owner]

    def _catch_up(self) -> None:
        """Take in what the team has published since this map last looked, if anything."""
        team = self.team_layers
        if self._changes.at != team.changes.end or self._walks.at != team.walks.end:
            self._take_in()

    def _take_in(self) -> None:
        team = self.team_layers
        # A teammate's every new cell, read from the layer's bytes (FULL is 1 unsigned too):
        # a big team's walks are several a cycle, and each lookup through get() costs more.
        own, ox, oy, ow, oh = self.own.storage_bytes()
        for robot, (x, y) in team.walks.read(self._walks):
            # Somebody drove through it, so it is free, whatever an echo said (a
            # teammate seen before its pose arrived looks like a wall).
            i, j = y - oy, x - ox
            if robot != self.owner and 0 <= i < oh and 0 <= j < ow and own[i * ow + j] == FULL:
                self._observe(x, y, 1, 0, 1, False, self._clock())  # a known cell: the storage stays
        # This robot's own published tiles (in a copy its whole team shares) change the
        # composition only where its own layer knows the cell: nothing to bring in.
        news = [n for n in team.changes.read(self._changes) if n[0] != self.owner]
        if not news:
            return
        if self.rule is MergeRule.MASTER_COPY:
            self._compose(news)
        else:
            for tx, ty in dict.fromkeys((tx, ty) for _, tx, ty, _ in news):
                self.recompose(tx, ty)

    def _compose(self, news: list[tuple[str, int, int, list[tuple[int, int]]]]) -> None:
        """Bring the view's cells that the team's composition changed up to date: own
        where this robot knows the cell, else the team's; a few cells byte by byte (as
        TeamLayers._learn), a tile with many composed afresh."""
        txs = [n[1] for n in news]
        tys = [n[2] for n in news]
        self._view.region(min(txs) * TILE, min(tys) * TILE, max(txs) * TILE + TILE - 1, max(tys) * TILE + TILE - 1)
        view, vx, vy, vw, _ = self._view.storage_bytes()  # holds every tile now: no growing below
        merged, mx, my, mw, _ = self.team_layers.merged.storage_bytes()
        own, ox, oy, ow, oh = self.own.storage_bytes()
        for _, tx, ty, cells in news:
            x0, y0 = tx * TILE, ty * TILE
            if len(cells) > _FEW_CHANGES:
                self.recompose(tx, ty)
                continue
            v0, m0 = (y0 - vy) * vw + x0 - vx, (y0 - my) * mw + x0 - mx
            if not (ox <= x0 and x0 + TILE <= ox + ow and oy <= y0 and y0 + TILE <= oy + oh):
                for i, j in cells:  # this robot knows nothing there
                    view[v0 + i * vw + j] = merged[m0 + i * mw + j]
                continue
            o0 = (y0 - oy) * ow + x0 - ox
            for i, j in cells:
                value = own[o0 + i * ow + j]
                view[v0 + i * vw + j] = merged[m0 + i * mw + j] if value == 255 else value

    def observe(self, x: int, y: int, dx: int, dy: int, empty: int, hit: bool, now: float) -> int:
        """Record an own observation: ``empty`` cells free from (x, y) stepping (dx, dy),
        then, if ``hit``, one full cell. Returns how many cells it taught us.

        Only cells the view does not already hold with that value are written to the own
        layer: "do not add information that already exists", which keeps the robots'
        layers nearly disjoint and their transfers small. Own observations go straight
        into the view under both rules: the robot's own copy is the master, and an
        observation made now is the latest.
        """
        self._catch_up()
        return self._observe(x, y, dx, dy, empty, hit, now)

    def _observe(self, x: int, y: int, dx: int, dy: int, empty: int, hit: bool, now: float) -> int:
        length = empty + hit
        if length <= 0:
            return 0
        box = run_box(x, y, dx, dy, length)
        seen = self._view.region(*box)
        pattern = _ray_pattern(empty, hit)
        if dx < 0 or dy < 0:
            pattern = pattern[::-1]  # the box runs west to east, north to south
        if seen.tobytes() == pattern:
            return 0  # the common case, checked without numpy's per-call overhead
        values = np.frombuffer(pattern, dtype=np.int8).reshape(seen.shape)
        news = seen != values
        count = int(news.sum())
        self.own.region(*box)[news] = values[news]
        seen[news] = values[news]
        self.own.touch(*box)
        for ty in range(box[1] // TILE, box[3] // TILE + 1):
            for tx in range(box[0] // TILE, box[2] // TILE + 1):
                self._own_time[(tx, ty)] = now
        return count

    def publish(self, board: Blackboard, writer: str = "mapping") -> int:
        """Put every own tile changed since the last call on the board; returns how many.

        What the team published since the view was last looked at is taken in first: a
        teammate's walk may free a cell this robot's own layer took for a wall (the
        teammate's pose had not arrived when its sonar echoed off it), and that
        correction is published too, even by a robot that no longer looks."""
        self._catch_up()
        dirty = self.own.take_dirty()
        for tx, ty in dirty:
            board.put(tile_path(tx, ty), self.own.tile(tx, ty).to_wire(), writer)
        return len(dirty)

    def accept(self, entry: Entry) -> bool:
        """Take in another robot's tile entry; malformed tiles are rejected and recorded."""
        where = parse_tile_path(entry.path)
        if where is None or entry.owner == self.owner or entry.deleted:
            return False
        try:
            tile = Tile.from_wire(entry.value, self.bound)
        except TileError as err:
            self.rejected.append(f"{entry.owner}/{entry.path}: {err}")
            return False
        if (tile.tx, tile.ty) != where:
            self.rejected.append(f"{entry.owner}/{entry.path}: tile origin does not match its path")
            return False
        self.add_tile(entry.owner, tile, entry.time)
        return True

    def add_tile(self, owner: str, tile: Tile, observed: float) -> None:
        """Take in a teammate's tile that has been validated already (into the team's layers:
        every map sharing them sees it)."""
        self.team_layers.add_tile(owner, tile, observed)

    def recompose(self, tx: int, ty: int) -> None:
        """Rebuild one tile of the view from this robot's layer and the team's, by the merge rule."""
        x0, y0 = tx * TILE, ty * TILE
        box = (x0, y0, x0 + TILE - 1, y0 + TILE - 1)
        out = self._view.region(*box)
        own = self.own.block(tx, ty)
        if self.rule is MergeRule.MASTER_COPY:
            merged = self.team_layers.merged.block(tx, ty)
            out[...] = UNKNOWN if merged is None else merged
            if own is not None:
                np.copyto(out, own, where=own != UNKNOWN)
            return
        team = self.team_layers
        holders = team.holders.get((tx, ty), set())
        layers = [(self._own_time.get((tx, ty), float("-inf")), own)]
        layers += [(team.tile_time.get((r, tx, ty), float("-inf")), team.layers[r].block(tx, ty))
                   for r in team.layers if r in holders and r != self.owner]
        out[...] = UNKNOWN
        for _, block in sorted(layers, key=lambda tb: -tb[0]):  # each fills only what those before it left
            if block is not None:
                np.copyto(out, block, where=(out == UNKNOWN) & (block != UNKNOWN))
