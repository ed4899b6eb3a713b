"""Seeded MovingAI-style maps of any size: rooms joined by doors, and mazes.

The bundled MovingAI maps are 32x32; benchmarks at scale (a team of 16, a 194x194
floor) need larger ones that nobody has to download. These follow the shapes of the
MovingAI ``room`` and ``maze`` sets (see ``../README.md``'s "collective bench"): square
rooms with one-cell walls and one-cell doors, and a maze of corridors of a given width
with one-cell walls. Same arguments, same map.

A name such as ``room-64-64-8`` or ``maze-128-128-2`` (``<kind>-<width>-<height>-<size>``,
optionally ``@<seed>``) names a generated map wherever a world is asked for by name.
"""

from __future__ import annotations

import random
import re

import numpy as np

from collective.sim.world import World

#: ``room-64-64-8``, ``maze-128-128-2@3``: kind, width, height, room or corridor size, seed.
NAME = re.compile(r"(room|maze)-(\d{1,4})-(\d{1,4})-(\d{1,3})(?:@(\d+))?")


def rooms(width: int, height: int, room: int, seed: int = 1) -> np.ndarray:
    """``blocked[y, x]``: rooms of ``room - 1`` free cells a side behind one-cell walls.

    Every room is joined to the next by a door on a random spanning tree, so every room
    is reachable; about a third of the remaining walls get a door as well (loops).
    """
    rng = random.Random(f"rooms/{width}/{height}/{room}/{seed}")
    blocked = np.zeros((height, width), dtype=bool)
    blocked[::room, :] = True
    blocked[:, ::room] = True
    # Rooms start one cell past each wall; the last may be cut short by the edge.
    cols, rows = (width - 2) // room + 1, (height - 2) // room + 1
    for (cx, cy), (nx, ny) in _spanning_walls(cols, rows, rng):
        if nx != cx:  # between east-west neighbours: a door in the wall column between them
            x, y = max(cx, nx) * room, cy * room + rng.randrange(1, min(room, height - cy * room))
        else:
            x, y = cx * room + rng.randrange(1, min(room, width - cx * room)), max(cy, ny) * room
        blocked[y, x] = False
    return blocked


def maze(width: int, height: int, corridor: int, seed: int = 1) -> np.ndarray:
    """``blocked[y, x]``: a perfect maze (one way between any two places) of corridors
    ``corridor`` cells wide between one-cell walls."""
    rng = random.Random(f"maze/{width}/{height}/{corridor}/{seed}")
    period = corridor + 1
    blocked = np.ones((height, width), dtype=bool)
    cols, rows = max(1, (width - 1) // period), max(1, (height - 1) // period)
    for cx in range(cols):
        for cy in range(rows):
            x, y = 1 + cx * period, 1 + cy * period
            blocked[y:y + corridor, x:x + corridor] = False
    for (cx, cy), (nx, ny) in _spanning_walls(cols, rows, rng, extra=0.0):
        x0, y0 = 1 + min(cx, nx) * period, 1 + min(cy, ny) * period
        if nx != cx:
            blocked[y0:y0 + corridor, x0 + corridor] = False
        else:
            blocked[y0 + corridor, x0:x0 + corridor] = False
    return blocked


def _spanning_walls(cols: int, rows: int, rng: random.Random, extra: float = 1 / 3,
                    ) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Walls to open between grid neighbours: a random spanning tree (a depth-first walk),
    plus each other wall with probability ``extra``."""
    start = (rng.randrange(cols), rng.randrange(rows))
    seen, stack, opened = {start}, [start], []
    while stack:
        cx, cy = stack[-1]
        nexts = [(cx + dx, cy + dy) for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))
                 if 0 <= cx + dx < cols and 0 <= cy + dy < rows and (cx + dx, cy + dy) not in seen]
        if not nexts:
            stack.pop()
            continue
        nxt = rng.choice(nexts)
        seen.add(nxt)
        stack.append(nxt)
        opened.append(((cx, cy), nxt))
    tree = {frozenset(w) for w in opened}
    for cx in range(cols):
        for cy in range(rows):
            for nxt in ((cx + 1, cy), (cx, cy + 1)):
                if nxt[0] < cols and nxt[1] < rows and frozenset(((cx, cy), nxt)) not in tree \
                        and rng.random() < extra:
                    opened.append(((cx, cy), nxt))
    return opened


def generated(name: str) -> World | None:
    """The generated world a name like ``room-64-64-8`` (or ``maze-128-128-2@3``) stands for,
    or ``None`` if the name is not one."""
    m = NAME.fullmatch(name)
    if m is None:
        return None
    kind, w, h, size = m.group(1), int(m.group(2)), int(m.group(3)), int(m.group(4))
    seed = int(m.group(5) or 1)
    if min(w, h) < 4 or size < 2 or size >= min(w, h):
        return None
    blocked = rooms(w, h, size, seed) if kind == "room" else maze(w, h, size, seed)
    return World(name, blocked, [], 16, 20.0, name)


def to_movingai(blocked: np.ndarray) -> str:
    """The MovingAI ``.map`` text of a grid (``@`` blocked, ``.`` free)."""
    h, w = blocked.shape
    rows = ["".join("@" if b else "." for b in row) for row in blocked]
    return "\n".join(["type octile", f"height {h}", f"width {w}", "map", *rows]) + "\n"
