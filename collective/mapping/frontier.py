"""Where the unknown is: stands and how many cycles away each is, over known-empty cells.

A stand is a known-empty cell from which one of the four sonars reaches an unknown
cell (a frontier cell, next to the unknown, is one): standing there, the robot learns
something. :class:`Planner` counts cycles (a move forward or a quarter turn each) from
the robot to every cell of a box of the map just big enough for the distance asked: a
wave over bit planes for the nearest stands (:meth:`Planner.near`), a search in C (scipy's
``csgraph``) over the passable (cell, heading) states for the farther ones
(:meth:`Planner.reach`). A robot looking for a stand a few cells away pays for those
cells only, and one whose nearest stand is across the map for one search of it
(README, "Coordinated exploration"); no replan is a Python loop over the grid.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Collection

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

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


@dataclass
class Reach:
    """How many cycles the robot needs to reach each cell of a box, over known-empty cells.

    A cycle is one move forward or one quarter turn, so the search runs over (cell,
    heading) states: the robot's real time, turns included. ``dist[i, j]`` is the
    cycles to stand on cell ``(x0 + j, y0 + i)`` facing any way (``inf``: not within
    ``limit``, or not reachable); ``stands`` marks the box's frontier stands.
    ``complete`` says the box holds every known cell, so what is not reached is not
    reachable at all.
    """

    start: Cell
    x0: int
    y0: int
    dist: np.ndarray
    #: Cycles per state (cell * 4 + heading) of the ``cells`` searched (flat box indices;
    #: ``None``: every cell of the box, in order). Only a path needs them per state.
    state_dist: np.ndarray
    stands: np.ndarray
    limit: int
    complete: bool
    cells: np.ndarray | None = None

    def reached_stands(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The frontier stands reached (start excluded): their x, y and cycles."""
        ok = self.stands & np.isfinite(self.dist)
        ok[self.start[1] - self.y0, self.start[0] - self.x0] = False
        i, j = np.nonzero(ok)
        return j + self.x0, i + self.y0, self.dist[i, j]

    def reached(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Which of the cells ``xs``, ``ys`` the search reached."""
        h, w = self.dist.shape
        i, j = ys - self.y0, xs - self.x0
        inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        out = np.zeros(len(xs), dtype=bool)
        out[inside] = np.isfinite(self.dist[i[inside], j[inside]])
        return out

    def path(self, target: Cell) -> list[Cell]:
        """The cells of a quickest way to ``target`` (start excluded)."""
        h, w = self.dist.shape
        i, j = target[1] - self.y0, target[0] - self.x0
        if not (0 <= i < h and 0 <= j < w) or not np.isfinite(self.dist[i, j]):
            return []
        # Walk back one cycle at a time: to the cell behind (it came forward) when that
        # is a cycle nearer, else to a quarter turn that is.
        if self.cells is None:
            states = self.state_dist.reshape(h, w, 4)
        else:
            states = np.full((h * w, 4), np.inf)
            states[self.cells] = self.state_dist.reshape(-1, 4)
            states = states.reshape(h, w, 4)
        hd = int(np.argmin(states[i, j]))
        back = [target]
        while states[i, j, hd] > 0:
            d = states[i, j, hd] - 1
            heading = Heading(hd)
            pi, pj = i - heading.dy, j - heading.dx
            if 0 <= pi < h and 0 <= pj < w and states[pi, pj, hd] == d:
                i, j = pi, pj
                back.append((j + self.x0, i + self.y0))
            else:
                hd = (hd + 1) % 4 if states[i, j, (hd + 1) % 4] == d else (hd + 3) % 4
        return back[::-1][1:]


class Planner:
    """Searches a robot's map; keeps the index arrays of the box shapes it searched last,
    since a box of the same radius has the same shape wherever the robot is."""

    KEPT = 8

    def __init__(self, sight: int = 1) -> None:
        #: How far a stand may be from the unknown cell it would let the robot sense.
        self.sight = max(sight, 1)
        #: Stands the robot stood on and still saw something unknown from (a sonar that
        #: fell short, a body in the way): from now on only a bordering unknown counts.
        self.spent: set[Cell] = set()
        self._shapes: dict[tuple[int, int], _Structure] = {}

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
        w, h = x1 - x0, y1 - y0
        passable, stands = self._box(view, x0, y0, w, h, start, blocked)
        si, sj = start[1] - y0, start[0] - x0
        if not complete:
            # Each cycle changes the distance from the start by one at most: only the
            # diamond of that radius can be reached, half the box's cells for its graph.
            passable &= np.add.outer(np.abs(np.arange(h) - si), np.abs(np.arange(w) - sj)) <= limit
        structure = self._shapes.pop((h, w), None) or _Structure(h, w)
        self._shapes[(h, w)] = structure  # most recent last
        while len(self._shapes) > self.KEPT:
            del self._shapes[next(iter(self._shapes))]
        # Only the passable cells are in the graph: in most boxes they are few.
        graph, cells = structure.graph(passable)
        source = int(np.searchsorted(cells, si * w + sj)) * 4 + int(heading)
        # Every edge weighs one cycle already, so the weights serve as they are: asking
        # csgraph for an unweighted search gives the same distances at half again the cost.
        found = dijkstra(graph, indices=source, limit=limit)
        dist = np.full(h * w, np.inf)
        dist[cells] = found.reshape(-1, 4).min(axis=1)
        return Reach(start, x0, y0, dist.reshape(h, w), found, stands, limit, complete, cells)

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

        Most frontiers are a few cells away, and for them a handful of steps costs less
        than building a graph; :meth:`reach` takes the farther ones.
        """
        x0, y0, side = start[0] - limit, start[1] - limit, 2 * limit + 1
        passable, stands = self._box(view, x0, y0, side, side, start, blocked)
        dist, level, died_out = _wave(passable, stands, int(heading), limit)
        return Reach(start, x0, y0, dist.min(axis=2), dist.reshape(-1), stands, level, died_out)


def _bits(mask: np.ndarray, row: int) -> int:
    """A boolean array as the bits of one int, its rows ``row`` bits apart (the bits
    between a row's end and the next row's start stay clear)."""
    h, w = mask.shape
    padded = np.zeros((h, row), dtype=bool)
    padded[:, :w] = mask
    return int.from_bytes(np.packbits(padded.reshape(-1), bitorder="little").tobytes(), "little")


def _wave(passable: np.ndarray, stands: np.ndarray, heading: int, limit: int) -> tuple[np.ndarray, int, bool]:
    """Cycles from the middle of a ``2 * limit + 1`` square box, facing ``heading``, to each
    (row, column, heading) state within ``limit`` (``inf``: not reached), growing one
    cycle at a time until a cycle reaches a stand; with the last cycle and whether the
    wave died out (the box holds all the robot can reach).

    Each heading's states are one int, a bit per cell and a clear bit after each row,
    so a move forward is a shift (the clear bit stops a row running into the next) and
    a quarter turn an or: a cycle is a dozen operations on ints, against as many numpy
    calls on (side, side, 4) arrays, which cost three times as much at these sizes.
    """
    side = passable.shape[0]
    row = side + 1
    open_, stand = _bits(passable, row), _bits(stands, row)
    front = [0, 0, 0, 0]
    front[heading] = 1 << (limit * row + limit)
    seen = list(front)
    waves: list[list[int]] = []
    level, died_out = 0, False
    while level < limit:
        level += 1
        n, e, s, w = front  # forward, per heading (N, E, S, W), then a quarter turn either way
        new = [(n >> row) | w | e, (e << 1) | n | s, (s << row) | e | w, (w >> 1) | s | n]
        new = [b & open_ & ~old for b, old in zip(new, seen)]
        anywhere = new[0] | new[1] | new[2] | new[3]
        if not anywhere:
            died_out = True  # all the robot can reach is in the box, and found
            break
        waves.append(new)
        seen = [a | b for a, b in zip(seen, new)]
        front = new
        if stand & anywhere:
            break
    dist = np.full((side, side, 4), np.inf)
    dist[limit, limit, heading] = 0
    if waves:
        # Every wave's four ints into one, so that one unpacking serves them all: each
        # plane gets its bits rounded up to whole bytes, so that each starts on a byte.
        plane = -(-side * row // 8) * 8
        packed = 0
        for k, planes in enumerate(waves):
            for hd, b in enumerate(planes):
                packed |= b << ((4 * k + hd) * plane)
        raw = np.frombuffer(packed.to_bytes(len(waves) * plane // 2, "little"), dtype=np.uint8)
        cells = np.unpackbits(raw, bitorder="little").reshape(len(waves), 4, plane)[:, :, :side * row]
        cells = cells.reshape(len(waves), 4, side, row)[:, :, :, :side].astype(bool)
        first = np.where(cells.any(axis=0), np.argmax(cells, axis=0) + 1.0, np.inf)
        dist = np.minimum(dist, first.transpose(1, 2, 0))
    return dist, level, died_out


class _Structure:
    """The neighbour index of an ``h`` x ``w`` box: for each cell, the cell ahead per
    heading (or -1 at the box's edge)."""

    def __init__(self, h: int, w: int) -> None:
        cells = np.arange(h * w, dtype=np.int32).reshape(h, w)
        ahead = np.full((h, w, 4), -1, dtype=np.int32)
        ahead[1:, :, 0] = cells[:-1]
        ahead[:, :-1, 1] = cells[:, 1:]
        ahead[:-1, :, 2] = cells[1:]
        ahead[:, 1:, 3] = cells[:, :-1]
        self.ahead = ahead.reshape(h * w, 4)
        self._compact = np.full(h * w + 1, -1, dtype=np.int32)  # the extra slot maps -1 to -1
        self._turns = np.array([3, 1], dtype=np.int32)

    def graph(self, passable: np.ndarray) -> tuple[csr_matrix, np.ndarray]:
        """The (cell, heading) graph over the passable cells only, and those cells (flat
        box indices, in graph order): from each state, forward when the next cell is
        passable, and a quarter turn either way. Built straight into CSR form, no sort."""
        cells = np.flatnonzero(passable.reshape(-1)).astype(np.int32)
        m = len(cells)
        compact = self._compact
        compact[cells] = np.arange(m, dtype=np.int32)
        ahead = compact[self.ahead[cells]]  # (m, 4): the passable cell ahead, or -1
        compact[cells] = -1
        headings = np.arange(4, dtype=np.int32)
        targets = np.empty((m, 4, 3), dtype=np.int32)
        targets[:, :, 0] = ahead * 4 + headings
        targets[:, :, 1:] = (np.arange(m, dtype=np.int32)[:, None, None] * 4
                             + (headings[:, None] + self._turns) % 4)
        forward = (ahead >= 0).reshape(-1)
        ok = np.ones((4 * m, 3), dtype=bool)
        ok[:, 0] = forward
        indices = targets.reshape(-1)[ok.reshape(-1)]
        indptr = np.zeros(4 * m + 1, dtype=np.int32)
        np.cumsum(2 + forward, out=indptr[1:])
        return csr_matrix((np.ones(len(indices)), indices, indptr), shape=(4 * m, 4 * m)), cells
