"""Seeded world generators: the larger and random maps the tests and ``bench team`` need.

The tests use two MovingAI maps (``room-32-32-4`` and ``maze-32-32-4``, kept beside the
checkout, not in it). These generators make maps of the same families at other sizes,
from a seed, so a run can be repeated anywhere:

* :func:`rooms`: square rooms of ``room`` free cells behind one-cell walls, joined by
  one-cell doors (a random spanning tree of doors, so every room is reachable, plus
  extra doors), like MovingAI's ``room-W-H-R`` maps;
* :func:`maze`: a perfect maze (depth-first, every corridor reachable) with corridors
  ``corridor`` cells wide and one-cell walls, like MovingAI's ``maze-W-H-C`` maps;
* :func:`scatter`: an open floor with a share of single blocked cells, like
  MovingAI's ``random-W-H-P`` maps;
* :func:`pillar_room`: a small room with a few pillars and robots started on cells
  along its outer wall, facing any way (the property test of the team's done rule).

Every map has a blocked border. Maps without start markers leave placement to
:meth:`collective.sim.world.World.with_robots`, as MovingAI maps do. A spec such as
``rooms:64:7:1`` (``KIND:SIDE:SIZE:SEED``) names one wherever a world is asked for
(:func:`from_spec`, :func:`collective.sim.world.load_world`).
"""

from __future__ import annotations

import random
from typing import Callable

import numpy as np

from collective.heading import Heading
from collective.sim.world import MAX_SIDE, World, WorldError, check_size


def _framed(height: int, width: int, fill: bool) -> np.ndarray:
    blocked = np.full((height, width), fill, dtype=bool)
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    return blocked


def _lattice(side: int, width: int, what: str) -> tuple[int, int, np.ndarray]:
    """A solid ``side`` x ``side`` map cut into ``n`` x ``n`` cells ``width`` wide with
    one-cell walls between them: (period, n, blocked)."""
    period = width + 1
    n = (side - 1) // period
    if n < 1:
        raise ValueError(f"a {side}-cell map has no room for {width}-cell {what}")
    return period, n, np.ones((side, side), dtype=bool)


def rooms(side: int, room: int, seed: int, extra_doors: float = 0.5) -> World:
    """A ``side`` x ``side`` map of rooms ``room`` cells wide, walls between, doors joining them."""
    rng = random.Random(seed)
    period, n, blocked = _lattice(side, room, "rooms")
    for i in range(n):
        for j in range(n):
            blocked[1 + i * period:1 + i * period + room, 1 + j * period:1 + j * period + room] = False
    walls = [((i, j), (i, j + 1)) for i in range(n) for j in range(n - 1)] + \
            [((i, j), (i + 1, j)) for i in range(n - 1) for j in range(n)]
    rng.shuffle(walls)
    # Kruskal over the rooms: a door on every tree wall, and on some of the others.
    parent = {(i, j): (i, j) for i in range(n) for j in range(n)}

    def root(c: tuple[int, int]) -> tuple[int, int]:
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    for a, b in walls:
        ra, rb = root(a), root(b)
        if ra != rb or rng.random() < extra_doors:
            parent[ra] = rb
            k = rng.randrange(room)
            (i, j), (_, bj) = a, b
            if bj != j:  # east-west neighbours: a door in the wall column between them
                blocked[1 + i * period + k, (j + 1) * period] = False
            else:
                blocked[(i + 1) * period, 1 + j * period + k] = False
    return World(f"rooms-{side}-{room}-s{seed}", blocked, [], source=f"generated: rooms({side}, {room}, {seed})")


def maze(side: int, corridor: int, seed: int) -> World:
    """A ``side`` x ``side`` perfect maze with corridors ``corridor`` cells wide."""
    rng = random.Random(seed)
    period, n, blocked = _lattice(side, corridor, "corridors")

    def open_cell(i: int, j: int) -> None:
        blocked[1 + i * period:1 + i * period + corridor, 1 + j * period:1 + j * period + corridor] = False

    seen = {(0, 0)}
    stack = [(0, 0)]
    open_cell(0, 0)
    while stack:
        i, j = stack[-1]
        nexts = [(i + di, j + dj) for di, dj in ((0, 1), (1, 0), (0, -1), (-1, 0))
                 if 0 <= i + di < n and 0 <= j + dj < n and (i + di, j + dj) not in seen]
        if not nexts:
            stack.pop()
            continue
        ni, nj = rng.choice(nexts)
        seen.add((ni, nj))
        open_cell(ni, nj)
        # Knock out the wall between the two corridor cells.
        y0, x0 = 1 + min(i, ni) * period, 1 + min(j, nj) * period
        if ni != i:
            blocked[y0 + corridor, x0:x0 + corridor] = False
        else:
            blocked[y0:y0 + corridor, x0 + corridor] = False
        stack.append((ni, nj))
    return World(f"maze-{side}-{corridor}-s{seed}", blocked, [], source=f"generated: maze({side}, {corridor}, {seed})")


def scatter(side: int, percent: int, seed: int) -> World:
    """A ``side`` x ``side`` open floor with ``percent`` % of its inner cells blocked at random."""
    rng = random.Random(seed)
    blocked = _framed(side, side, False)
    inner = [(x, y) for y in range(1, side - 1) for x in range(1, side - 1)]
    for x, y in rng.sample(inner, len(inner) * percent // 100):
        blocked[y, x] = True
    return World(f"scatter-{side}-{percent}-s{seed}", blocked, [],
                 source=f"generated: scatter({side}, {percent}, {seed})")


def pillar_room(width: int, height: int, pillars: int, robots: int, seed: int) -> World:
    """A room of ``width`` x ``height`` free cells (inside its wall) with up to ``pillars``
    single-cell pillars, and ``robots`` start markers on free cells along the outer wall,
    each facing a random way. Pillars never cut the room apart."""
    rng = random.Random(seed)
    blocked = _framed(height + 2, width + 2, False)
    inner = [(x, y) for y in range(2, height) for x in range(2, width)]
    rng.shuffle(inner)
    placed = 0
    for x, y in inner:
        if placed >= pillars:
            break
        blocked[y, x] = True
        free = ~blocked
        sx, sy = next((cx, cy) for cy in range(1, height + 1) for cx in range(1, width + 1) if free[cy, cx])
        probe = World("probe", blocked, [(sx, sy, Heading.NORTH)])
        if probe.reachable().sum() != free.sum():
            blocked[y, x] = False  # it would close off a pocket: leave it out
        else:
            placed += 1
    wall_side = [(x, y) for y in range(1, height + 1) for x in range(1, width + 1)
                 if not blocked[y, x] and (x in (1, width) or y in (1, height))]
    cells = rng.sample(wall_side, min(robots, len(wall_side)))
    starts = [(x, y, Heading(rng.randrange(4))) for x, y in cells]
    return World(f"pillars-{width}x{height}-p{pillars}-s{seed}", blocked, starts,
                 source=f"generated: pillar_room({width}, {height}, {pillars}, {robots}, {seed})")


def to_text(world: World) -> str:
    """The map in the `.world` format (start markers included), to save or to show."""
    rows = [["#" if b else "." for b in row] for row in world.blocked]
    for x, y, h in world.starts:
        rows[y][x] = "^>v<"[h]
    return "\n".join("".join(r) for r in rows) + "\n"


#: The generators a spec names, by kind, with what SIZE is and the most it may be (at least 1;
#: scatter's 0 to 100).
GENERATORS: dict[str, tuple[Callable[[int, int, int], World], str, int]] = {}


def from_spec(spec: str) -> World | None:
    """The map a ``KIND:SIDE:SIZE:SEED`` spec (``rooms:64:7:1``) names, or ``None`` if
    ``spec`` is not one; raises :class:`WorldError` for a malformed one, before making
    anything (a map too big for a robot's map is refused, not built)."""
    kind, colon, rest = spec.partition(":")
    if kind not in GENERATORS or not colon:
        return None
    make, what, most = GENERATORS[kind]
    form = f"{kind}:SIDE:{what.upper()}:SEED"
    parts = rest.split(":")
    try:
        side, size, seed = (int(p) for p in parts)
    except ValueError:
        raise WorldError(spec, None, f"a generated map is {form}: three integers after the kind") from None
    check_size(spec, side, side)
    if seed < 0:  # Python's generators ignore the sign: -1 would make seed 1's map
        raise WorldError(spec, None, f"in {form}, SEED must be 0 or more, not {seed}")
    least = 0 if kind == "scatter" else 1
    if not least <= size <= most:
        raise WorldError(spec, None, f"in {form}, {what.upper()} must be {least} to {most}, not {size}")
    try:
        made = make(side, size, seed)
    except ValueError as err:  # a side too small for the size
        raise WorldError(spec, None, str(err)) from None
    made.source = spec  # what the user wrote, for the errors that name the world
    return made


GENERATORS.update(rooms=(rooms, "room", MAX_SIDE), maze=(maze, "corridor", MAX_SIDE),
                  scatter=(scatter, "percent", 100))
