"""The SRF08's light sensor on a grid: what a light target adds to a reading, and line of sight.

One model, used both by the simulator (what a sensor reads) and by the search task (what
a target it has already located adds, so that light is not taken for a new one); the
README's "Light" section gives it in full:

* a target ``d`` cells away (centre to centre), within the sensing range ``R`` and in
  line of sight, adds ``PEAK * (1 - d / (R + 1)) * cos(a)`` to a sensor whose axis is
  ``a`` away from the target's direction, and nothing to one facing away (``a`` >= 90
  degrees); a target on the robot's own cell adds ``PEAK`` to all four sides;
* light travels between cell centres and a blocked cell on the way stops it; where the
  line passes exactly through a corner it gets through unless both cells at the corner
  are blocked.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Callable

from collective.heading import SIDES, Heading

Cell = tuple[int, int]
#: What a target on the robot's own cell adds to a reading (raw SRF08 units, 0..255).
PEAK = 120
#: How far either side of the centre line the two sight lines run (cells): far enough
#: from every corner to fall on one side of it, too close to matter anywhere else.
_SIDE_STEP = 1e-6


def added_light(dx: int, dy: int, axis: Heading, range_cells: int) -> float:
    """What a target ``(dx, dy)`` cells away adds to the sensor facing ``axis`` (line of sight aside)."""
    if dx == 0 and dy == 0:
        return float(PEAK)
    d = math.hypot(dx, dy)
    if d > range_cells:
        return 0.0
    cos = (dx * axis.dx + dy * axis.dy) / d
    return PEAK * (1.0 - d / (range_cells + 1)) * cos if cos > 0 else 0.0


@lru_cache(maxsize=4096)
def sight_lines(dx: int, dy: int) -> tuple[tuple[Cell, ...], tuple[Cell, ...]]:
    """The cells strictly between a cell and the one ``(dx, dy)`` from it, along two lines
    just either side of the line between their centres (relative to the first cell)."""
    length = math.hypot(dx, dy)
    if length == 0:
        return (), ()
    nx, ny = -dy / length * _SIDE_STEP, dx / length * _SIDE_STEP
    return _traverse(0.5 + nx, 0.5 + ny, dx, dy), _traverse(0.5 - nx, 0.5 - ny, dx, dy)


def _traverse(x0: float, y0: float, dx: int, dy: int) -> tuple[Cell, ...]:
    """Cells the segment from ``(x0, y0)`` along ``(dx, dy)`` crosses, ends excluded (a grid walk)."""
    x, y = math.floor(x0), math.floor(y0)
    sx, sy = (dx > 0) - (dx < 0), (dy > 0) - (dy < 0)
    t_x = ((x + (sx > 0)) - x0) / dx if dx else math.inf
    t_y = ((y + (sy > 0)) - y0) / dy if dy else math.inf
    step_x, step_y = (abs(1 / dx) if dx else math.inf), (abs(1 / dy) if dy else math.inf)
    out: list[Cell] = []
    while True:
        if t_x < t_y:
            x, t_x = x + sx, t_x + step_x
        else:
            y, t_y = y + sy, t_y + step_y
        if (x, y) == (dx, dy) or len(out) > abs(dx) + abs(dy):
            return tuple(out)
        out.append((x, y))


def in_sight(blocked: Callable[[int, int], bool], frm: Cell, to: Cell) -> bool:
    """Whether light gets from cell ``frm`` to cell ``to`` (``blocked(x, y)``: a cell stops it)."""
    fx, fy = frm
    return any(all(not blocked(fx + cx, fy + cy) for cx, cy in line)
               for line in sight_lines(to[0] - fx, to[1] - fy))


@lru_cache(maxsize=64)
def disk(radius: int) -> tuple[Cell, ...]:
    """Offsets within ``radius`` cells (centre to centre), nearest first."""
    r = int(radius)
    cells = [(dx, dy) for dy in range(-r, r + 1) for dx in range(-r, r + 1) if dx * dx + dy * dy <= radius * radius]
    return tuple(sorted(cells, key=lambda c: (c[0] ** 2 + c[1] ** 2, c[1], c[0])))


def facing_sides(dx: int, dy: int, heading: Heading) -> tuple[str, ...]:
    """The sides of a robot facing ``heading`` whose sensors a target ``(dx, dy)`` away lights."""
    if dx == 0 and dy == 0:
        return SIDES
    return tuple(s for s in SIDES if dx * heading.relative(s).dx + dy * heading.relative(s).dy > 0)
