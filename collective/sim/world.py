"""Worlds: the `.world` format, MovingAI `.map` files, start placement and ground truth.

`.world`: lines starting ``;`` are comments, or ``; key: value`` settings for the keys
in :data:`SETTINGS`; every other line is a row of cells, north up: ``#`` blocked,
``.`` free, ``^ > v <`` a robot's start cell and heading, ``*`` a light target on a free
cell. Rows may differ in length; beyond the grid everything is blocked. Robots are
numbered in reading order.

MovingAI `.map`: ``type``, ``height``, ``width``, ``map`` header lines, then the rows;
``@ O T W`` blocked, ``. G S`` free. It has no start markers, so robots are placed; it
has no targets either, so they are placed too (:meth:`World.with_targets`).
"""

from __future__ import annotations

import random
from collections import deque
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np

from collective.body import BodySpec
from collective.grid import DEFAULT_BOUND
from collective.heading import Heading, step
from collective.sim import BUNDLED
from collective.text import count

Cell = tuple[int, int]
#: ``; key: value`` settings a world file may carry, with their defaults. A light target
#: farther than ``light_range_cells`` (centre to centre) adds nothing to a light reading;
#: the sonar margin (README, "The mapping task") is the simulated bodies'.
_BODY = BodySpec()
SETTINGS: dict[str, float] = {"cell_inches": _BODY.cell_inches, "sonar_range_ft": _BODY.sonar_range_inches / 12,
                              "light_range_cells": _BODY.light_range_cells,
                              "sonar_margin_inches": _BODY.sonar_margin_inches,
                              "sonar_margin_fraction": _BODY.sonar_margin_fraction}
#: Settings that count something, so must be whole numbers.
_WHOLE = {"cell_inches", "light_range_cells"}
#: Settings that may be 0 (no margin); every other one must be positive.
_MAY_BE_ZERO = {"sonar_margin_inches", "sonar_margin_fraction"}
#: The most each setting may be: a cell of 100 feet, a sonar reaching 1000 feet, a light
#: seen across the largest map (a margin's own bound is checked with the cell it is in).
_MOST = {"cell_inches": 1200, "sonar_range_ft": 1000, "light_range_cells": 4096,
         "sonar_margin_inches": 1200, "sonar_margin_fraction": 1}
#: The widest and tallest world: a robot's map holds cells within ±DEFAULT_BOUND of the
#: origin in whole tiles, and the world's cells, and the blocked cells just beyond its
#: edge that a sonar may echo off, must all fit.
MAX_SIDE = DEFAULT_BOUND - 1
_MOVINGAI_BLOCKED, _MOVINGAI_FREE = set("@OTW"), set(".GS")


class WorldError(ValueError):
    """A world file is missing or malformed; the message names the file and line."""

    def __init__(self, source: str, line: int | None, message: str) -> None:
        where = f"{source}:{line}" if line else source
        super().__init__(f"{where}: {message}")
        self.source, self.line = source, line


@dataclass
class World:
    """A grid world: ``blocked[y, x]``, start poses, settings, and where it came from."""

    name: str
    blocked: np.ndarray
    starts: list[tuple[int, int, Heading]]
    cell_inches: int = _BODY.cell_inches
    sonar_range_ft: float = _BODY.sonar_range_inches / 12
    source: str = ""
    #: Light targets (free cells), in reading order then placement order.
    targets: list[Cell] = field(default_factory=list)
    light_range_cells: int = _BODY.light_range_cells
    #: The simulated bodies' sonar margin: these inches plus this fraction of a reading.
    sonar_margin_inches: float = _BODY.sonar_margin_inches
    sonar_margin_fraction: float = _BODY.sonar_margin_fraction
    #: Cells-to-the-first-blocked-cell tables, one per heading, built on demand; nested
    #: lists, because every simulated sonar ping reads one cell of them.
    _reach: dict[Heading, list[list[int]]] = field(default_factory=dict, repr=False)

    @property
    def height(self) -> int:
        return int(self.blocked.shape[0])

    @property
    def width(self) -> int:
        return int(self.blocked.shape[1])

    @property
    def sonar_range_inches(self) -> int:
        return int(self.sonar_range_ft * 12)

    def is_blocked(self, x: int, y: int) -> bool:
        return not (0 <= x < self.width and 0 <= y < self.height) or bool(self.blocked[y, x])

    def cells_to_wall(self, x: int, y: int, heading: Heading) -> int:
        """How many cells along ``heading`` the first blocked cell is (1 = adjacent)."""
        table = self._reach.get(heading)
        if table is None:
            table = self._reach[heading] = _reach_table(self.blocked, heading).tolist()
        return table[y][x]

    def reachable(self, starts: list[tuple[int, int, Heading]] | None = None) -> np.ndarray:
        """Ground truth: the free cells a robot can drive to from the starts."""
        return _flood(~self.blocked, [(x, y) for x, y, _ in (starts or self.starts)])

    def target_region(self) -> np.ndarray:
        """Where targets may be: the cells reachable from the start markers, or, without
        markers, the largest open region (where placed robots start)."""
        return self.reachable() if self.starts else _largest_region(self)

    def with_targets(self, k: int, seed: int) -> World:
        """This world with ``k`` more targets on distinct cells of :meth:`target_region`, chosen
        by the seed: never on a start marker or an existing target, and never side by side
        (diagonals included) with another target, so that each is one light to locate."""
        if k < 0:
            raise WorldError(self.source or self.name, None, f"cannot place {k} targets")
        if k == 0:
            return self
        rng = random.Random(f"{seed}/targets")
        ys, xs = np.nonzero(self.target_region())
        free = [(int(x), int(y)) for x, y in zip(xs, ys)]
        rng.shuffle(free)
        taken = {(x, y) for x, y, _ in self.starts}
        placed: list[Cell] = []
        for cell in free:
            if len(placed) == k:
                break
            if cell in taken or any(max(abs(cell[0] - t[0]), abs(cell[1] - t[1])) <= 1
                                    for t in (*self.targets, *placed)):
                continue
            placed.append(cell)
        if len(placed) < k:
            raise WorldError(self.source or self.name, None,
                             f"has {len(free)} reachable cells, room for only {len(placed)} more targets "
                             f"(two cells apart, off the starts), not {k}")
        return replace(self, targets=[*self.targets, *placed])

    def with_robots(self, n: int, seed: int) -> list[tuple[int, int, Heading]]:
        """Start poses for ``n`` robots: the file's markers first, then placed ones.

        Placed robots go in pairs on free cells along the outer wall, side by side and
        facing opposite ways along it, spread evenly round it from a seeded offset.
        """
        if n < 1:
            raise WorldError(self.source or self.name, None, f"a team needs at least one robot, not {n}")
        if n <= len(self.starts):
            return list(self.starts[:n])
        walk = outer_wall_walk(self, self.starts[0][:2] if self.starts else None)
        taken = {(x, y) for x, y, _ in self.starts}
        poses = list(self.starts)
        # Slots of two round the wall; the file's markers fill the first ones.
        slots = (n + 1) // 2
        phase = walk.index(self.starts[0][:2]) if self.starts and self.starts[0][:2] in walk \
            else random.Random(seed).randrange(len(walk) or 1)
        for k in range(len(self.starts) // 2, slots + 1):
            if len(poses) >= n:
                break
            base = phase + (k * len(walk)) // slots
            placed = _place_pair(walk, base, taken, n - len(poses))
            if placed is None:
                raise WorldError(self.source or self.name, None,
                                 f"has {count(len(self.starts), 'start cell')} and no room along its outer "
                                 f"wall to place {count(n, 'robot')}")
            poses += placed
        if len(poses) < n:
            raise WorldError(self.source or self.name, None,
                             f"has {count(len(self.starts), 'start cell')} and no room along its outer wall to place "
                             f"{count(n, 'robot')}")
        return poses[:n]


def _place_pair(walk: list[Cell], base: int, taken: set[Cell], wanted: int,
                ) -> list[tuple[int, int, Heading]] | None:
    """One robot, or two side by side facing opposite ways, at or after ``base`` on the walk."""
    size = len(walk)
    for offset in range(size):
        i = (base + offset) % size
        a, b = walk[i], walk[(i + 1) % size]
        if a in taken or b in taken or abs(a[0] - b[0]) + abs(a[1] - b[1]) != 1:
            continue
        ahead = next(h for h in Heading if step(a, h) == b)
        taken.update({a, b})
        if wanted == 1:
            return [(a[0], a[1], ahead)]
        return [(a[0], a[1], ahead.back()), (b[0], b[1], ahead)]
    return None


def outer_wall_walk(world: World, start: Cell | None = None) -> list[Cell]:
    """Free cells along the outermost wall in walking order (left hand on the wall).

    The walk starts from ``start`` or the first such cell in reading order and follows
    the wall round once; cells appear once, in the order first reached.
    """
    outside = _exterior_blocked(world)
    reach = world.reachable([(*start, Heading.NORTH)]) if start else _largest_region(world)
    # A free reachable cell with the exterior (or the grid's edge) beside it, as a set:
    # the walk below asks about every cell it passes, so placement stays linear.
    padded = np.pad(outside, 1, constant_values=True)
    beside = padded[:-2, 1:-1] | padded[2:, 1:-1] | padded[1:-1, :-2] | padded[1:-1, 2:]
    ys, xs = np.nonzero(reach & beside)
    candidates = set(zip(xs.tolist(), ys.tolist()))
    if not candidates:
        return []
    first = start if start in candidates else min(candidates, key=lambda c: (c[1], c[0]))
    # Face so the exterior wall is on the left, then keep the left hand on it.
    heading = next((h for h in Heading if _outside(outside, world, *step(first, h.left()))), Heading.NORTH)
    free = ~np.pad(world.blocked, 1, constant_values=True)  # index = cell + 1: no bounds checks
    # Per heading, the turns to try in order (left, ahead, right, back) as (heading, dx, dy).
    tries = {h: [(t, t.dx, t.dy) for t in (h.left(), h, h.right(), h.back())] for h in Heading}
    (x, y), order, seen = first, [first], {first}
    for _ in range(8 * len(candidates) + 8):
        for turn, dx, dy in tries[heading]:
            if free[y + dy + 1, x + dx + 1]:
                x, y, heading = x + dx, y + dy, turn
                break
        if (x, y) == first:
            break
        if (x, y) not in seen and (x, y) in candidates:
            seen.add((x, y))
            order.append((x, y))
    return order


def _largest_region(world: World) -> np.ndarray:
    """The largest 4-connected set of free cells (where a team without markers starts);
    of equal ones, the first in reading order."""
    labels, sizes = _components(~world.blocked)
    if not sizes:
        return np.zeros_like(world.blocked, dtype=bool)
    return labels == 1 + sizes.index(max(sizes))


def _outside(outside: np.ndarray, world: World, x: int, y: int) -> bool:
    return not (0 <= x < world.width and 0 <= y < world.height) or bool(outside[y, x])


def _exterior_blocked(world: World) -> np.ndarray:
    """Blocked cells joined (4-connected, through blocked cells) to beyond the grid."""
    h, w = world.blocked.shape
    ring = np.zeros((h, w), dtype=bool)
    ring[[0, -1], :] = ring[:, [0, -1]] = True
    ys, xs = np.nonzero(world.blocked & ring)
    return _flood(world.blocked, list(zip(xs.tolist(), ys.tolist())))


def _flood(passable: np.ndarray, seeds: list[Cell]) -> np.ndarray:
    """The cells of ``passable`` 4-connected to the (passable) seeds, inside the grid."""
    labels, _ = _components(passable)
    wanted = {int(labels[y, x]) for x, y in seeds} - {0}
    return np.isin(labels, sorted(wanted))


def _components(passable: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Every 4-connected component of ``passable``: labels (0 where not passable, then
    1, 2, ... in reading order of each component's first cell) and each one's size.

    One breadth-first pass over flat bytes, so a grid costs time linear in its area
    (numpy's per-element indexing would cost ten times as much)."""
    h, w = passable.shape
    width = w + 2  # a border of walls: neighbours never leave the array
    open_ = bytearray(np.pad(passable, 1, constant_values=False).astype(np.uint8).tobytes())
    labels = [0] * len(open_)
    sizes: list[int] = []
    for first in range(width, len(open_) - width):
        if not open_[first] or labels[first]:
            continue
        label = len(sizes) + 1
        labels[first], queue, size = label, deque([first]), 1
        while queue:
            i = queue.popleft()
            for j in (i + 1, i - 1, i + width, i - width):
                if open_[j] and not labels[j]:
                    labels[j] = label
                    size += 1
                    queue.append(j)
        sizes.append(size)
    grid = np.array(labels, dtype=np.int32).reshape(h + 2, width)
    return grid[1:-1, 1:-1], sizes


def _reach_table(blocked: np.ndarray, heading: Heading) -> np.ndarray:
    """For every cell, the number of steps along ``heading`` to the first blocked cell
    (beyond the grid counts as blocked)."""
    # Turn the grid so ``heading`` points east, then per row: the next blocked column at
    # or after x + 1, by a running minimum from the east edge.
    turns = {Heading.EAST: 0, Heading.NORTH: 3, Heading.WEST: 2, Heading.SOUTH: 1}[heading]
    grid = np.rot90(blocked, turns)
    h, w = grid.shape
    cols = np.where(grid, np.arange(w), w)
    ahead = np.full((h, w), w, dtype=np.int64)
    ahead[:, :-1] = np.minimum.accumulate(cols[:, :0:-1], axis=1)[:, ::-1]
    return np.rot90((ahead - np.arange(w)).astype(np.int32), -turns)


# -- loading ------------------------------------------------------------------------------
def load_world(name_or_path: str) -> World:
    """A bundled world by name, a `.world` / `.map` file by path, or a generated map by its
    spec (``rooms:64:7:1``, ``maze:128:2:1``: see :mod:`collective.sim.generate`)."""
    if not name_or_path:
        raise WorldError("''", None, f"no world given: a bundled one ({', '.join(BUNDLED)}), a .world or "
                                             ".map file, or a generated map, KIND:SIDE:SIZE:SEED")
    if name_or_path in BUNDLED:
        text = resources.files("collective.sim").joinpath(f"worlds/{name_or_path}.world").read_text()
        return parse_world(text, name_or_path, name_or_path)
    path = Path(name_or_path)
    if not path.exists():
        from collective.sim.generate import from_spec  # generate builds on this module

        made = from_spec(name_or_path)
        if made is not None:
            return made
    try:
        text = path.read_text()
    except FileNotFoundError:
        kinds = ""
        if ":" in name_or_path:  # looks like a generated map's spec, of a kind there is none of
            from collective.sim.generate import GENERATORS

            kinds = f"; generated maps: {', '.join(f'{k}:SIDE:SIZE:SEED' for k in GENERATORS)}"
        raise WorldError(name_or_path, None, f"no such world file (bundled worlds: {', '.join(BUNDLED)}{kinds})") \
            from None
    except (OSError, UnicodeDecodeError) as err:
        raise WorldError(name_or_path, None, f"cannot read world file: {err}") from None
    if path.suffix == ".map":
        return parse_movingai(text, path.stem, name_or_path)
    return parse_world(text, path.stem, name_or_path)


def check_size(source: str, width: int, height: int) -> None:
    """Raise :class:`WorldError` unless a world of ``width`` x ``height`` cells fits a robot's map."""
    if not (1 <= width <= MAX_SIDE and 1 <= height <= MAX_SIDE):
        raise WorldError(source, None, f"is {width}x{height} cells: a world must be 1 to {MAX_SIDE} cells each way "
                                       "(a robot's map holds no more)")


def parse_world(text: str, name: str, source: str) -> World:
    """Parse the `.world` format; raises :class:`WorldError` naming the bad line."""
    settings = dict(SETTINGS)
    rows: list[tuple[int, str]] = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.rstrip()
        if line.startswith(";"):
            key, sep, value = line[1:].partition(":")
            key = key.strip()
            if sep and key in SETTINGS:
                try:
                    settings[key] = float(value)
                except ValueError:
                    raise WorldError(source, lineno, f"setting {key} needs a number, got {value.strip()!r}") from None
                v = settings[key]
                if not 0 <= v <= _MOST[key] or (v == 0 and key not in _MAY_BE_ZERO):  # nan fails 0 <= v
                    raise WorldError(source, lineno, f"setting {key} must be {'0' if key in _MAY_BE_ZERO else 'more than 0'}"
                                                     f" and at most {_MOST[key]}, not {value.strip()}")
                if key in _WHOLE and not settings[key].is_integer():
                    raise WorldError(source, lineno, f"setting {key} must be a whole number")
            continue
        if not line.strip():
            continue
        bad = next((i for i, c in enumerate(line) if c not in "#.^>v<*"), None)
        if bad is not None:
            raise WorldError(source, lineno, f"unexpected character {line[bad]!r} in column {bad + 1} "
                                             "(cells are # . ^ > v < *)")
        rows.append((lineno, line))
    if not rows:
        raise WorldError(source, None, "has no rows of cells")
    width = max(len(r) for _, r in rows)
    check_size(source, width, len(rows))
    if settings["sonar_range_ft"] * 12 < settings["cell_inches"]:
        raise WorldError(source, None, f"the sonar's range ({settings['sonar_range_ft']:g} ft) does not reach past "
                                       f"the robot's own cell ({settings['cell_inches']:g} inches): nothing could be mapped")
    blocked = np.ones((len(rows), width), dtype=bool)
    starts = []
    targets: list[tuple[int, Cell]] = []
    for y, (lineno, row) in enumerate(rows):
        for x, c in enumerate(row):
            blocked[y, x] = c == "#"
            if c in "^>v<":
                starts.append((x, y, Heading.from_char(c)))
            elif c == "*":
                targets.append((lineno, (x, y)))
    if not BodySpec(int(settings["cell_inches"]), sonar_margin_inches=settings["sonar_margin_inches"],
                    sonar_margin_fraction=settings["sonar_margin_fraction"]).margin_ok():
        raise WorldError(source, None, "a sonar margin must be under a cell (sonar_margin_inches) and under a "
                                       "whole reading (sonar_margin_fraction)")
    world = World(name, blocked, starts, int(settings["cell_inches"]), settings["sonar_range_ft"], source,
                  [cell for _, cell in targets], int(settings["light_range_cells"]),
                  settings["sonar_margin_inches"], settings["sonar_margin_fraction"])
    if targets:
        region = world.target_region()
        for lineno, (x, y) in targets:
            if not region[y, x]:
                raise WorldError(source, lineno, f"the target in column {x + 1} is walled in: "
                                                 "no robot can reach it")
    return world


def parse_movingai(text: str, name: str, source: str) -> World:
    """Parse a MovingAI `.map` file; raises :class:`WorldError` naming the bad line."""
    lines = text.splitlines()
    header: dict[str, tuple[str, int]] = {}  # each header's value and line
    lineno = 0
    while lineno < len(lines):
        parts = lines[lineno].split()
        lineno += 1
        if parts == ["map"]:
            break
        if len(parts) != 2 or parts[0] not in ("type", "height", "width"):
            raise WorldError(source, lineno, f"expected a 'type', 'height', 'width' or 'map' header line, "
                                             f"got {lines[lineno - 1]!r}")
        header[parts[0]] = (parts[1], lineno)
    else:
        raise WorldError(source, None, "has no 'map' line before its rows")
    sizes = []
    for key in ("height", "width"):
        if key not in header:
            raise WorldError(source, lineno, f"the header has no '{key}' line before 'map'")
        value, at = header[key]
        if not value.isdigit():
            raise WorldError(source, at, f"'{key}' must be a whole number, got {value!r}")
        sizes.append(int(value))
    height, width = sizes
    check_size(source, width, height)
    body = lines[lineno:lineno + height]
    if len(body) < height:
        raise WorldError(source, lineno + len(body), f"has {len(body)} rows, header says {height}")
    blocked = np.ones((height, width), dtype=bool)
    for y, row in enumerate(body):
        if len(row.rstrip("\r")) != width:
            raise WorldError(source, lineno + y + 1, f"row is {len(row)} cells wide, header says {width}")
        for x, c in enumerate(row[:width]):
            if c in _MOVINGAI_FREE:
                blocked[y, x] = False
            elif c not in _MOVINGAI_BLOCKED:
                raise WorldError(source, lineno + y + 1, f"unexpected character {c!r} in column {x + 1}")
    return World(name, blocked, [], 16, 20.0, source)
