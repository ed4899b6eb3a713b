"""The team's map: each robot's own layer plus the others', composed by a merge rule.

Each robot observes into its own layer; other robots' layers arrive as tiles on the
blackboard (``map/<tx>/<ty>``). The working view a robot plans on is the layers
composed cell by cell by a :class:`MergeRule`:

* ``MASTER_COPY`` (the thesis, the default): the robot's own layer first, then the
  others' in team order, each filling only cells still unknown — "do not add
  information that already exists".
* ``LATEST_OBSERVATION``: of the layers that know a cell, the one whose tile was
  observed most recently wins (own observations are always the newest when made).
"""

from __future__ import annotations

from collections import deque
from enum import Enum
from typing import Any, Sequence

import numpy as np

from collective.blackboard import Blackboard, Entry
from collective.grid import DEFAULT_BOUND, TILE, UNKNOWN, OccupancyGrid, Tile, TileError, run_box

MAP_SECTION = "map"
#: The view's record of which layer a cell comes from is int8: positions in the order
#: from here on are one value, and a tile from one of those is always composed afresh.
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


#: Most cells a tile may change for a map to take it in cell by cell (see TeamMap._learn).
_FEW_CHANGES = 24


def _changes(before: Tile, tile: Tile, shared: dict[str, Any] | None) -> list[tuple[int, int, int]] | None:
    """The cells (row, column, value) in which ``tile`` differs from ``before``, or ``None``
    when they are too many to take in one by one or one of them became unknown (a layer
    that forgets must be composed afresh). Left in ``shared`` for the next map holding
    ``before``."""
    if shared is not None:
        known = shared.get("changes")
        if known is not None and known[0] is before:
            return known[1]
    flat = np.flatnonzero(tile.cells != before.cells)
    changes: list[tuple[int, int, int]] | None = None
    if len(flat) <= _FEW_CHANGES:
        values = tile.cells.ravel()[flat].tolist()
        if UNKNOWN not in values:
            changes = [(int(k) // TILE, int(k) % TILE, v) for k, v in zip(flat.tolist(), values)]
    if shared is not None:
        shared["changes"] = (before, changes)
    return changes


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


class TeamMap:
    """A robot's own layer, copies of the others' layers, and the composed view."""

    def __init__(self, owner: str, team: list[str], rule: MergeRule = MergeRule.MASTER_COPY,
                 bound: int = DEFAULT_BOUND) -> None:
        self.owner = owner
        self.rule = rule
        self.bound = bound
        #: Priority for the master-copy rule: own first, then the team in its order.
        self.order = [owner] + [r for r in team if r != owner]
        self.own = OccupancyGrid(bound)
        self.view = OccupancyGrid(bound)
        self.layers: dict[str, OccupancyGrid] = {owner: self.own}
        self._tile_time: dict[tuple[str, int, int], float] = {}
        # Per tile, the teammates whose layers hold it (composing a tile looks at those
        # only), and per view cell the position in ``order`` of the layer the view takes
        # it from (-1: none; capped at _FAR): under the master-copy rule a teammate's new
        # tile then updates the view by itself, in a few array operations whatever the
        # team's size, instead of the tile being composed from every layer.
        self._holders: dict[tuple[int, int], set[str]] = {}
        # Per (teammate, tx, ty), the tile last taken in: its layer holds exactly that.
        self._taken: dict[tuple[str, int, int], Tile] = {}
        self._source = OccupancyGrid(bound)
        self._position = {r: i for i, r in enumerate(self.order)}
        # The latest reasons only: a rogue peer must not grow a robot's memory.
        self.rejected: deque[str] = deque(maxlen=REJECTIONS_KEPT)

    def observe(self, x: int, y: int, dx: int, dy: int, empty: int, hit: bool, now: float) -> int:
        """Record an own observation: ``empty`` cells free from (x, y) stepping (dx, dy),
        then, if ``hit``, one full cell. Returns how many cells it taught us.

        Only cells the view does not already hold with that value are written to the own
        layer: "do not add information that already exists", which keeps the robots'
        layers nearly disjoint and their transfers small. Own observations go straight
        into the view under both rules: the robot's own copy is the master, and an
        observation made now is the latest.
        """
        length = empty + hit
        if length <= 0:
            return 0
        box = run_box(x, y, dx, dy, length)
        seen = self.view.region(*box)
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
        self._source.region(*box)[news] = 0  # our own layer, first in the order
        self.own.touch(*box)
        for ty in range(box[1] // TILE, box[3] // TILE + 1):
            for tx in range(box[0] // TILE, box[2] // TILE + 1):
                self._tile_time[(self.owner, tx, ty)] = now
        return count

    def publish(self, board: Blackboard, writer: str = "mapping") -> int:
        """Put every own tile changed since the last call on the board; returns how many."""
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

    def add_tile(self, owner: str, tile: Tile, observed: float, shared: dict[str, Any] | None = None) -> None:
        """Take in a teammate's tile that has been validated already.

        ``shared``: a scratch dict of the tile's (its entry's :meth:`~collective.blackboard.Entry.shared`)
        where the cells it changes from the version before are left for the other maps of
        the process: each map that held that version (the same object) then updates only
        those cells, without working them out again.
        """
        layer = self.layers.get(owner)
        if layer is None:
            layer = self.layers[owner] = OccupancyGrid(self.bound)
            if owner not in self.order:
                self.order.append(owner)
                self._position[owner] = len(self.order) - 1
        tx, ty = tile.tx, tile.ty
        key = (owner, tx, ty)
        self._tile_time[key] = observed
        before = self._taken.get(key)
        self._taken[key] = tile
        position = self._position[owner]
        if before is not None and position < _FAR and self.rule is MergeRule.MASTER_COPY:
            changes = _changes(before, tile, shared)
            if changes is not None and self._learn(layer, position, changes, tx, ty):
                return
        x0, y0 = tx * TILE, ty * TILE
        box = (x0, y0, x0 + TILE - 1, y0 + TILE - 1)
        layer.region(*box)[...] = tile.cells  # a teammate's layer is never published: no dirty mark
        self._holders.setdefault((tx, ty), set()).add(owner)
        if not self._update(position, tile.cells, box):
            self.recompose(tx, ty)

    def _learn(self, layer: OccupancyGrid, position: int, changes: list[tuple[int, int, int]],
               tx: int, ty: int) -> bool:
        """Bring a few changed cells of a teammate's tile (``position`` in the order; the
        tile held before is in ``layer``) into its layer and the view, byte by byte: what
        :meth:`_update` does for those cells, without numpy's per-call overhead. ``False``
        (nothing done) if a grid does not hold the tile yet."""
        spots = layer.tile_bytes(tx, ty), self.view.tile_bytes(tx, ty), self._source.tile_bytes(tx, ty)
        if None in spots:
            return False
        (held, h0, hw), (view, v0, vw), (source, s0, sw) = spots  # type: ignore[misc]
        if vw != sw:
            return False  # the view and its sources always grow alike; if not, compose
        for i, j, value in changes:
            held[h0 + i * hw + j] = value
            k = i * vw + j
            # The supplier is none (255 unsigned), this layer or one after it: ours now.
            if source[s0 + k] >= position:
                view[v0 + k] = value
                source[s0 + k] = position
        return True

    def _update(self, position: int, cells: np.ndarray, box: tuple[int, int, int, int]) -> bool:
        """Bring a teammate's new tile (its ``cells`` over ``box``; ``position`` in the order)
        into the view by itself; ``False`` if the tile must be composed afresh instead.

        Under the master-copy rule a layer only learns (a known cell never becomes unknown
        again), so the new tile changes exactly the cells it knows that are supplied by
        its own layer, by one after it in the order, or by none. A tile that forgets a
        cell it supplied is composed afresh, and so is every tile under the latest rule
        (whose own observations go straight into the view: only composing the whole
        tile gives what it always gave).
        """
        if position >= _FAR or self.rule is not MergeRule.MASTER_COPY:
            return False
        source = self._source.region(*box)
        mine = _POSITIONS[position]
        # Array against array throughout: a numpy scalar operand costs as much again.
        known = cells != _UNKNOWN_TILE
        if 1 in ((source == mine) > known).tobytes():
            return False  # it forgot a cell it supplied
        known &= source.view(np.uint8) >= mine.view(np.uint8)  # -1 (none) is 255 unsigned: last
        np.copyto(self.view.region(*box), cells, where=known)
        np.copyto(source, mine, where=known)
        return True

    def recompose(self, tx: int, ty: int) -> None:
        """Rebuild one tile of the view from the layers, by the merge rule."""
        holders = self._holders.get((tx, ty), set())
        if self.rule is MergeRule.MASTER_COPY:
            ranked = [r for r in self.order if r == self.owner or r in holders]
        else:
            held = [r for r in self.layers if r == self.owner or r in holders]
            ranked = sorted(held, key=lambda r: -self._tile_time.get((r, tx, ty), float("-inf")))
        x0, y0 = tx * TILE, ty * TILE
        box = (x0, y0, x0 + TILE - 1, y0 + TILE - 1)
        out, source = self.view.region(*box), self._source.region(*box)
        out[...] = UNKNOWN
        source[...] = -1
        for r in ranked:  # each fills only what the ones before it left unknown
            block = self.layers[r].block(tx, ty)
            if block is None:
                continue
            gaps = (out == UNKNOWN) & (block != UNKNOWN)
            out[gaps] = block[gaps]
            source[gaps] = min(self._position[r], _FAR)

    def layer_known(self, owner: str) -> int:
        """How many cells ``owner``'s layer knows (0 for a robot not heard from)."""
        layer = self.layers.get(owner)
        return 0 if layer is None else layer.known_count()
