"""The search task's way-finding: breadth-first over the map, nearest cells first.

The search walks to cells (a sighting to confirm, an unsearched stretch), not to the
mapping task's frontiers, and may plan through unknown cells: it keeps its own search,
which expands ahead first, then to the sides, then back, so among equally near cells a
robot keeps its heading.
"""

from __future__ import annotations

from collections import deque
from typing import Collection, Iterator

from collective.grid import EMPTY, UNKNOWN, OccupancyGrid
from collective.heading import Heading

Cell = tuple[int, int]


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
