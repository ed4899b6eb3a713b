"""Mapping (thesis 5.4): sonar readings into the map, then "move forward".

The thesis's map_world does two things, and they are two knowledge sources here:

* :class:`MapBuilder` marks, every cycle right after sensor management, the cells each
  sonar ray crosses as empty and the cell it hits as full, except where a teammate
  stands (teammates are not walls) and on cells somebody has driven through (those
  are free whatever an echo says). It issues no command, so it needs no arbitration,
  and every behavior decides on a map that includes this cycle's readings.
* :class:`Mapping` asks to move forward; it gets attention when the cell ahead is free.
"""

from __future__ import annotations

from collective.heading import SIDES, step
from collective.mapping.board import MappingBoard
from collective.mapping.rays import Ray, sonar_ray

#: Mapping's attention when the way ahead is free; object recognition outranks it.
FORWARD_ATTENTION = 0.5


class Mapping:
    """Asks to move forward one cell when the way ahead is free."""

    name = "mapping"

    def attention(self, board: MappingBoard) -> float:
        return FORWARD_ATTENTION if board.side_free("front") else 0.0

    def act(self, board: MappingBoard) -> None:
        board.blackboard.put("motion", "forward", self.name)


class MapBuilder:
    """Marks the four rays of the current cell in the robot's own map layer."""

    name = "map-builder"

    def __init__(self) -> None:
        self.learned = 0
        self._last: tuple[object, ...] = ()

    def run(self, board: MappingBoard) -> None:
        # Turning in place, or standing still, gives the same four rays again: key them
        # by absolute direction (north, east, south, west) so a turn does not look new.
        # Only teammates in line with the robot can clip its rays.
        h, (x, y) = board.heading, board.cell
        seen = (x, y, tuple(board.reading(SIDES[(a - h) % 4]) for a in range(4)),
                tuple(p[:2] for p in board.teammates().values() if p[0] == x or p[1] == y))
        if seen != self._last:
            self._last = seen
            self.learned += self.map_cell(board)

    @staticmethod
    def map_cell(board: MappingBoard) -> int:
        """Mark what this cycle's readings say around the robot; returns cells learned."""
        cfg = board.config
        origin = board.cell
        now = board.clock()
        learned = 0
        x0, y0 = origin
        in_line = [(x - x0, y - y0) for x, y, _ in board.teammates().values() if x == x0 or y == y0]
        for side in SIDES:
            heading = board.heading.relative(side)
            ray = sonar_ray(heading, board.reading(side), cfg.cell_inches,
                            cfg.sonar_range_inches, cfg.sonar_margin)
            if in_line:
                ray = _clip_at_teammates(in_line, ray)
            x, y = step(origin, heading)
            hit = ray.hit
            if hit:
                far = step(origin, heading, ray.empty + 1)
                hit = far not in board.team_walked and far not in board.own_walked
            learned += board.map.observe(x, y, heading.dx, heading.dy, ray.empty, hit, now)
        return learned


def _clip_at_teammates(offsets: list[tuple[int, int]], ray: Ray) -> Ray:
    """Stop ``ray`` at the nearest teammate on it; ``offsets`` are teammates in line with us."""
    for dx, dy in offsets:
        if (dx == 0) == (dy == 0):
            continue  # sharing our cell: not on any one ray
        if (_sign(dx), _sign(dy)) == (ray.heading.dx, ray.heading.dy):
            ray = ray.clipped(abs(dx) + abs(dy))
    return ray


def _sign(v: int) -> int:
    return (v > 0) - (v < 0)
