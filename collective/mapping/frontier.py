"""Where the unknown is: stands and how many cycles away each is, over known-empty cells.

A stand is a known-empty cell from which one of the four sonars reaches an unknown
cell (a frontier cell, next to the unknown, is one): standing there, the robot learns
something. :class:`Planner` counts cycles (a move forward or a quarter turn each) from
the robot to every cell of a box of the map just big enough for the distance asked,
with a wave over bit planes: each heading's states are one Python int with a bit per
cell, so a cycle of the wave is a few dozen operations on ints, each in C over the box. A
small box for the nearest stands (:meth:`Planner.near`), a box of the radius asked for
the farther ones (:meth:`Planner.reach`): a robot looking for a stand a few cells away
pays for those cells only, and one whose nearest stand is across the map for one
search of it (README, "Coordinated exploration"); no replan is a Python loop over the
grid's cells.
"""

from __future__ import annotations

from functools import cached_property, reduce
from operator import or_
from typing import Collection

import numpy as np

from collective.grid import EMPTY, FULL, UNKNOWN, OccupancyGrid
from collective.heading import Heading

Cell = tuple[int, int]
#: The four neighbours of a 3x3 block's centre.
_CROSS = np.array([[False, True, False], [True, False, True], [False, True, False]])


def frontier_mask(view: OccupancyGrid) -> tuple[np.ndarray, int, int]:
    """A boolean array of frontier cells (known empty, next to an unknown one) and the
    team-frame coordinate of its [0, 0]."""
    ox, oy = view.origin
    h, w = view.cells.shape
    return frontier_cells(view.window(ox - 1, oy - 1, w + 2, h + 2)), ox, oy


def frontier_cells(around: np.ndarray) -> np.ndarray:
    """The frontier cells of a box (known empty, next to an unknown cell), from its cells
    with a one-cell margin."""
    unknown = around == UNKNOWN
    near_unknown = unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
    return (around[1:-1, 1:-1] == EMPTY) & near_unknown


def is_stand(view: OccupancyGrid, cell: Cell, sight: int = 1, blocked: Collection[Cell] = ()) -> bool:
    """Whether ``cell`` is (still) a stand: known empty, with an unknown cell that one of
    its four sonars would reach, ``sight`` cells or nearer over known-empty cells that
    are not ``blocked`` (a teammate or a body stops a sonar as a wall does)."""
    x, y = cell
    if view.get(x, y) != EMPTY or cell in blocked:
        return False
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        for k in range(1, sight + 1):
            at = (x + dx * k, y + dy * k)
            v = view.get(*at)
            if v != EMPTY or at in blocked:
                if v == UNKNOWN and at not in blocked:
                    return True
                break
    return False


def _sight_stands(around: np.ndarray, sight: int) -> np.ndarray:
    """Stands of a box, from its cells with a ``sight``-cell margin: known-empty cells
    from which a sonar, along a row or a column, reaches an unknown cell ``sight`` cells
    away or nearer over known-empty cells. Standing there the robot learns that cell, so
    it need not drive up to every unknown wall cell it has seen the floor beside."""
    if sight == 1:
        return frontier_cells(around)  # the same cells, in a few array operations
    empty = around == EMPTY
    out = np.zeros(around.shape, dtype=bool)
    for grid, flip in ((around, False), (around, True), (around.T, False), (around.T, True)):
        g = grid[:, ::-1] if flip else grid
        h, w = g.shape
        col = np.arange(w)
        # The first cell east of each cell (after it in its row) that is not empty.
        stop = np.where(g != EMPTY, col, w)
        first = np.minimum.accumulate(stop[:, ::-1], axis=1)[:, ::-1]
        after = np.empty_like(first)
        after[:, :-1], after[:, -1] = first[:, 1:], w
        seen = np.take_along_axis(g, np.minimum(after, w - 1), axis=1)
        sees = (after < w) & (after - col <= sight) & (seen == UNKNOWN)
        sees = sees[:, ::-1] if flip else sees
        out |= sees.T if grid is not around else sees
    out &= empty
    return out[sight:-sight, sight:-sight]


class Reach:
    """How many cycles the robot needs to reach each cell of a box, over known-empty cells.

    A cycle is one move forward or one quarter turn, so the search runs over (cell,
    heading) states: the robot's real time, turns included. It is a wave over bit
    planes: ``waves[k - 1]`` holds the states first reached at cycle ``k``, an int per
    heading with a bit per cell of the box (rows ``w + 1`` bits apart, the extra bit
    clear). ``stands`` marks the box's frontier stands. ``limit``: no state within it
    was left out (a far search's radius; the near search's last cycle). ``complete``
    says nothing reachable lies beyond what the wave reached: a far search's box holds
    every known cell, or the near search's wave died out.
    """

    def __init__(self, start: Cell, heading: int, x0: int, y0: int, stands: np.ndarray, limit: int,
                 complete: bool, waves: list[list[int]], hits: list[tuple[int, int]], seen: int) -> None:
        self.start, self.heading, self.x0, self.y0 = start, heading, x0, y0
        self.stands, self.limit, self.complete = stands, limit, complete
        self.waves = waves
        #: (cycle, the stands first reached then) for each cycle that reached any.
        self._hits = hits
        #: Every cell reached by any heading, start included.
        self._seen = seen
        self._h, self._w = stands.shape
        self._row = self._w + 1

    def reached_stands(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The frontier stands reached (start excluded): their x, y and cycles, in
        row-major order."""
        if not self._hits:
            empty = np.zeros(0, dtype=np.intp)
            return empty, empty, np.zeros(0)
        # Each stand is hit once: unpack the hits' union, then read each stand's bit in
        # every cycle's hits (bytes, not bits: a far search hits at many cycles, and its
        # box is big).
        bits = self._h * self._row
        planes = [b for _, b in self._hits]
        flat = np.flatnonzero(_unpack([reduce(or_, planes)], bits)[0])
        raw = _raw(planes, bits)
        k = np.argmax((raw[:, flat >> 3] >> (flat & 7).astype(np.uint8)) & 1, axis=0)
        levels = np.array([level for level, _ in self._hits], dtype=float)[k]
        return flat % self._row + self.x0, flat // self._row + self.y0, levels

    def reached(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Which of the cells ``xs``, ``ys`` the search reached."""
        h, w = self._h, self._w
        i, j = ys - self.y0, xs - self.x0
        inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        seen = _unpack([self._seen], h * self._row)[0].reshape(h, self._row)
        out = np.zeros(len(xs), dtype=bool)
        out[inside] = seen[i[inside], j[inside]]
        return out

    @cached_property
    def dist(self) -> np.ndarray:
        """The cycles to stand on each cell of the box, facing any way (``inf``: not
        reached): ``dist[i, j]`` for cell ``(x0 + j, y0 + i)``."""
        h, w, row = self._h, self._w, self._row
        dist = np.full(h * row, np.inf)
        dist[(self.start[1] - self.y0) * row + self.start[0] - self.x0] = 0
        if self.waves:
            any_heading = _unpack([a | b | c | d for a, b, c, d in self.waves], h * row)
            first = np.where(any_heading.any(axis=0), np.argmax(any_heading, axis=0) + 1.0, np.inf)
            dist = np.minimum(dist, first)
        return dist.reshape(h, row)[:, :w]

    def cycles_to(self, cell: Cell, heading: int) -> int | None:
        """The cycle at which the wave first reached the state (``cell``, ``heading``)."""
        i, j = cell[1] - self.y0, cell[0] - self.x0
        if not (0 <= i < self._h and 0 <= j < self._w):
            return None
        return next((k for k in range(len(self.waves) + 1) if self._at(i, j, heading, k)), None)

    def path(self, target: Cell) -> list[Cell]:
        """The cells of a quickest way to ``target`` (start excluded)."""
        i, j = target[1] - self.y0, target[0] - self.x0
        if not (0 <= i < self._h and 0 <= j < self._w):
            return []
        row = self._row
        bit = 1 << (i * row + j)
        # A stand's first cycle is that of the hits holding it (far fewer than the cycles).
        level = next((k for k, b in self._hits if b & bit), None)
        if level is None:
            level = next((k + 1 for k, planes in enumerate(self.waves) if any(b & bit for b in planes)), None)
        if level is None:
            return []
        # The lowest heading reached first, then back one cycle at a time: to the cell
        # behind (it came forward) when that state is a cycle nearer, else to a quarter
        # turn that is.
        hd = next(h for h in range(4) if self.waves[level - 1][h] & bit)
        back = [target]
        while level > 0:
            level -= 1
            heading = Heading(hd)
            pi, pj = i - heading.dy, j - heading.dx
            if 0 <= pi < self._h and 0 <= pj < self._w and self._at(pi, pj, hd, level):
                i, j = pi, pj
                back.append((j + self.x0, i + self.y0))
            else:
                hd = (hd + 1) % 4 if self._at(i, j, (hd + 1) % 4, level) else (hd + 3) % 4
        return back[::-1][1:]

    def _at(self, i: int, j: int, hd: int, level: int) -> bool:
        """Whether the state (box cell ``i``, ``j``; heading ``hd``) was first reached at ``level``."""
        if level == 0:
            return (j + self.x0, i + self.y0) == self.start and hd == self.heading
        return bool(self.waves[level - 1][hd] >> (i * self._row + j) & 1)


class Planner:
    """Searches a robot's map, and keeps the stands it has spent."""

    def __init__(self, sight: int = 1) -> None:
        #: How far a stand may be from the unknown cell it would let the robot sense.
        self.sight = max(sight, 1)
        #: Stands the robot stood on and still saw something unknown from (a sonar that
        #: fell short, a body in the way): from now on only a bordering unknown counts.
        self.spent: set[Cell] = set()

    def reach(self, view: OccupancyGrid, start: Cell, heading: Heading, limit: int,
              blocked: Collection[Cell] = ()) -> Reach:
        """Cycles from ``start`` facing ``heading`` to the cells within ``limit`` of them,
        over known-empty cells (every cell, when the box of that radius holds the map).

        The start is passable whatever the map says (the robot stands on it);
        ``blocked`` cells (teammates, obstructions) are not.
        """
        ox, oy = view.origin
        sh, sw = view.cells.shape
        # No cell within ``limit`` cycles lies outside the box of that Manhattan radius,
        # and none beyond the map's storage is known.
        x0, y0 = max(start[0] - limit, ox), max(start[1] - limit, oy)
        x1, y1 = min(start[0] + limit + 1, ox + sw), min(start[1] + limit + 1, oy + sh)
        complete = (x0, y0, x1, y1) == (ox, oy, ox + sw, oy + sh)
        if complete:
            limit = 6 * sw * sh  # the whole map is in the box: search all of it
        passable, stands = self._box(view, x0, y0, x1 - x0, y1 - y0, start, blocked)
        return _wave(start, int(heading), x0, y0, passable, stands, limit, first_stand=False, complete=complete)

    def stands(self, view: OccupancyGrid) -> tuple[np.ndarray, np.ndarray]:
        """The x and y of every stand of the whole map as far as the map alone says (no
        teammate in the way, no stand spent): every stand a search can find is among them."""
        ox, oy = view.origin
        h, w = view.cells.shape
        m = self.sight
        i, j = np.nonzero(_sight_stands(view.window(ox - m, oy - m, w + 2 * m, h + 2 * m), m))
        return j + ox, i + oy

    def is_stand(self, view: OccupancyGrid, cell: Cell, blocked: Collection[Cell] = ()) -> bool:
        """Whether ``cell`` is a stand as this planner's searches count them."""
        return is_stand(view, cell, 1 if cell in self.spent else self.sight, blocked)

    def _box(self, view: OccupancyGrid, x0: int, y0: int, w: int, h: int, start: Cell,
             blocked: Collection[Cell]) -> tuple[np.ndarray, np.ndarray]:
        """The passable cells and the stands of a box, from one copy of it with the sight
        as margin. Blocked cells (teammates, bodies) stop a sonar as walls do, so no
        stand sees through them; a spent stand counts only if it borders the unknown."""
        m = self.sight
        around = view.window(x0 - m, y0 - m, w + 2 * m, h + 2 * m)
        for bx, by in blocked:
            if x0 - m <= bx < x0 + w + m and y0 - m <= by < y0 + h + m:
                around[by - y0 + m, bx - x0 + m] = FULL
        stands = _sight_stands(around, m)
        for sx, sy in self.spent:
            if x0 <= sx < x0 + w and y0 <= sy < y0 + h:
                i, j = sy - y0 + m, sx - x0 + m
                stands[i - m, j - m] = bool((around[i - 1:i + 2, j - 1:j + 2][_CROSS] == UNKNOWN).any())
        passable = around[m:-m, m:-m] == EMPTY
        passable[start[1] - y0, start[0] - x0] = True
        return passable, stands

    def near(self, view: OccupancyGrid, start: Cell, heading: Heading, limit: int,
             blocked: Collection[Cell] = ()) -> Reach:
        """Like :meth:`reach`, for the nearest stands: a wave over a small box that stops
        at the first cycle reaching a stand (its ``limit`` says which).

        Most frontiers are a few cells away, and for them a handful of cycles over a
        small box costs less than a box of the radius a farther one needs.
        """
        x0, y0, side = start[0] - limit, start[1] - limit, 2 * limit + 1
        passable, stands = self._box(view, x0, y0, side, side, start, blocked)
        return _wave(start, int(heading), x0, y0, passable, stands, limit, first_stand=True, complete=False)


def _bits(mask: np.ndarray, row: int) -> int:
    """A boolean array as the bits of one int, its rows ``row`` bits apart (the bits
    between a row's end and the next row's start stay clear)."""
    h, w = mask.shape
    padded = np.zeros((h, row), dtype=bool)
    padded[:, :w] = mask
    return int.from_bytes(np.packbits(padded.reshape(-1), bitorder="little").tobytes(), "little")


def _raw(planes: list[int], bits: int) -> np.ndarray:
    """Ints of ``bits`` bits each (as :func:`_bits` makes them) as a (len, bytes) array
    of their little-endian bytes, with one conversion for all of them."""
    size = -(-bits // 8)
    return np.frombuffer(b"".join(b.to_bytes(size, "little") for b in planes), dtype=np.uint8).reshape(len(planes), size)


def _unpack(planes: list[int], bits: int) -> np.ndarray:
    """Ints of ``bits`` bits each (as :func:`_bits` makes them) as a (len, bits) boolean array."""
    return np.unpackbits(_raw(planes, bits), axis=1, bitorder="little")[:, :bits].astype(bool)


def _wave(start: Cell, heading: int, x0: int, y0: int, passable: np.ndarray, stands: np.ndarray, limit: int,
          first_stand: bool, complete: bool) -> Reach:
    """The wave from ``start`` facing ``heading`` over the box at (``x0``, ``y0``) of
    ``passable`` cells, one cycle at a time, to ``limit`` cycles, until it dies out
    (the box holds all the robot can reach) or, with ``first_stand``, until a cycle
    reaches a stand.

    Each heading's states are one int, a bit per cell and a clear bit after each row,
    so a move forward is a shift (the clear bit stops a row running into the next) and
    a quarter turn an or: a cycle is a few dozen operations on ints (each in C, over
    the box's bits), with no graph to build first. A stand is
    one the wave reaches at a cycle after the start's, so a start that is a stand (one
    spent, still beside the unknown) does not stop the near search.
    """
    h, w = passable.shape
    row = w + 1
    open_, stand = _bits(passable, row), _bits(stands, row)
    here = 1 << ((start[1] - y0) * row + start[0] - x0)
    front = [0, 0, 0, 0]
    front[heading] = here
    # Per heading, the passable states not reached yet: a new state is a candidate that
    # is still free, and leaves the free ones; the stands not reached yet, likewise
    # (fewer operations a cycle than masking with what was seen).
    free = [open_, open_, open_, open_]
    free[heading] &= ~here
    unreached = stand & ~here
    waves: list[list[int]] = []
    hits: list[tuple[int, int]] = []
    level = 0
    while level < limit:
        level += 1
        n, e, s, w_ = front  # forward, per heading (N, E, S, W), then a quarter turn either way
        new = [((n >> row) | w_ | e) & free[0], ((e << 1) | n | s) & free[1],
               ((s << row) | e | w_) & free[2], ((w_ >> 1) | s | n) & free[3]]
        anywhere = new[0] | new[1] | new[2] | new[3]
        if not anywhere:
            # All the robot can reach is in the box, and found. A far search's box counts
            # as complete only when it holds the whole map: choose() then stands by
            # (beyond a teammate in the way, say) rather than taking "nothing reachable"
            # for "nothing left".
            complete = complete or first_stand
            break
        waves.append(new)
        free = [f ^ b for f, b in zip(free, new)]
        front = new
        hit = unreached & anywhere
        if hit:
            unreached ^= hit
            hits.append((level, hit))
            if first_stand:
                break
    if not first_stand:
        level = limit  # as far as asked: a wave that died out reached all it could
    reached = here | open_ & ~(free[0] & free[1] & free[2] & free[3])  # a cell is reached in any heading
    return Reach(start, heading, x0, y0, stands, level, complete, waves, hits, reached)
