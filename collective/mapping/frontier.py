"""Where the unknown is: frontier cells and the shortest way to the nearest one.

A frontier stand is a known-empty cell next to an unknown one: standing there, the
sonars will learn something. Breadth-first search over known-empty cells finds the
nearest, expanding ahead first, then to the sides, then back, so among equally near
targets the robot keeps its heading and avoids going back the way it came.
"""

from __future__ import annotations

from collections import deque
from typing import Callable, Collection, Iterator

import numpy as np

from collective.grid import EMPTY, UNKNOWN, OccupancyGrid
from collective.heading import Heading

Cell = tuple[int, int]


def frontier_mask(view: OccupancyGrid) -> tuple[np.ndarray, int, int]:
    """A boolean array of frontier stands and the team-frame coordinate of its [0, 0]."""
    padded = np.pad(view.cells, 1, constant_values=UNKNOWN)
    unknown = padded == UNKNOWN
    near_unknown = unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
    ox, oy = view.origin
    return (view.cells == EMPTY) & near_unknown, ox, oy


def has_frontier(view: OccupancyGrid) -> bool:
    """Whether any known-empty cell borders an unknown one (reachable or not)."""
    return bool(frontier_mask(view)[0].any())


def plan_to_frontier(view: OccupancyGrid, start: Cell, heading: Heading,
                     blocked: Collection[Cell] = (), accept: Callable[[Cell], bool] = lambda c: True,
                     ) -> list[Cell] | None:
    """The path (start excluded) to the nearest acceptable frontier stand, or ``None``.

    The start cell is passable whatever the map says (the robot is standing on it);
    ``blocked`` cells (teammates) are not.
    """
    stands, ox, oy = frontier_mask(view)
    h, w = stands.shape
    came: dict[Cell, Cell | None] = {}
    for cx, cy in reach(view, start, heading, blocked, came):
        j, i = cx - ox, cy - oy
        if 0 <= i < h and 0 <= j < w and stands[i, j] and accept((cx, cy)):
            return path_from(came, (cx, cy))
    return None


def reach(view: OccupancyGrid, start: Cell, heading: Heading, blocked: Collection[Cell],
          came: dict[Cell, Cell | None], through_unknown: bool = False) -> Iterator[Cell]:
    """Cells reachable from ``start`` over known-empty cells, nearest first, start excluded.

    Among equally near cells, those ahead come first, then to the sides, then back. Each
    cell's predecessor goes into ``came`` (for :func:`path_from`) before it is yielded. The
    start is passable whatever the map says; ``blocked`` cells are not. With
    ``through_unknown``, unknown cells within the map's extent are passable too (an
    optimistic plan, for heading where the map does not reach yet).
    """
    passable = (EMPTY, UNKNOWN) if through_unknown else (EMPTY,)
    ox, oy = view.origin
    cells = view.cells
    h, w = cells.shape
    steps = [(d.dx, d.dy) for d in (heading, heading.left(), heading.right(), heading.back())]
    came[start] = None
    queue = deque([start])
    blocked = set(blocked)
    while queue:
        cx, cy = cur = queue.popleft()
        if cur != start:
            yield cur
        for dx, dy in steps:
            nxt = (cx + dx, cy + dy)
            if nxt in came or nxt in blocked:
                continue
            nj, ni = nxt[0] - ox, nxt[1] - oy
            if 0 <= ni < h and 0 <= nj < w and cells[ni, nj] in passable:
                came[nxt] = cur
                queue.append(nxt)


def path_from(came: dict[Cell, Cell | None], cell: Cell) -> list[Cell]:
    """The way from the search's start to ``cell`` (start excluded), from :func:`reach`'s ``came``."""
    path = []
    node: Cell | None = cell
    while node is not None and came[node] is not None:
        path.append(node)
        node = came[node]
    return path[::-1]


def is_stand(view: OccupancyGrid, cell: Cell) -> bool:
    """Whether ``cell`` is (still) a frontier stand."""
    x, y = cell
    if view.get(x, y) != EMPTY:
        return False
    return any(view.get(x + dx, y + dy) == UNKNOWN for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)))
