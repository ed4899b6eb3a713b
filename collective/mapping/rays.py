"""Sonar geometry (board.cpp's map_world): which cells one range reading tells about.

A reading of ``r`` inches on a side means the object is ``r // cell + 1`` cells away
along that side's axis: every cell before it is empty and that cell is full. No echo
(after the zero retries) means nothing within range: every cell the sonar could have
seen is empty and nothing is full.

A robot stopped in the middle of its cell reads a wall ``k`` cells away as ``k - 1/2``
cells of inches, halfway between two edges (whole numbers of cells), so a reading
within a margin of an edge says less than it seems: the object is in the cell on one
side of that edge or the other. Such a reading marks only the cells before
both free, and nothing full (README, "The mapping task"): under realistic noise the
last cells of long rays were the team map's only wrong cells.
"""

from __future__ import annotations

from dataclasses import dataclass

from collective.body import BodySpec
from collective.heading import Heading


@dataclass(slots=True)
class Ray:
    """What one sonar reading says: ``empty`` cells free along ``heading``, then maybe a hit.

    Not frozen: four are made every cycle and a frozen dataclass costs four times as much.
    """

    heading: Heading
    empty: int
    hit: bool

    def cells(self, origin: tuple[int, int]) -> tuple[list[tuple[int, int]], tuple[int, int] | None]:
        """The empty cells in order from ``origin`` outwards, and the full cell (if any)."""
        x, y = origin
        dx, dy = self.heading.dx, self.heading.dy
        free = [(x + dx * i, y + dy * i) for i in range(1, self.empty + 1)]
        hit = (x + dx * (self.empty + 1), y + dy * (self.empty + 1)) if self.hit else None
        return free, hit

    def clipped(self, cells_to_obstacle: int) -> Ray:
        """This ray stopped short of something that is not a wall (a teammate) that far away."""
        if cells_to_obstacle > self.empty + (1 if self.hit else 0):
            return self
        return Ray(self.heading, cells_to_obstacle - 1, False)


@dataclass(frozen=True, slots=True)
class SonarMargin:
    """How close to a cell edge (a whole number of cells of inches) a reading leaves its
    last cells unmarked: ``inches`` plus ``fraction`` of the reading, as a sonar's error
    grows with range (never more than a third of a cell, so a reading in the middle
    third between two edges always counts). Readings must be from the robot's middle,
    as a simulated body's are and a BrainStem body's are made (its calibration's
    ``sonar_offset_inches``)."""

    inches: float
    fraction: float

    @classmethod
    def of(cls, body: BodySpec) -> SonarMargin:
        """The margin a body's spec gives (its robot TOML's ``[body]``, or its world's; the
        defaults are :class:`~collective.body.BodySpec`'s)."""
        return cls(body.sonar_margin_inches, body.sonar_margin_fraction)


def sonar_ray(heading: Heading, reading: int | None, cell_inches: int, range_inches: int,
              margin: SonarMargin | None = None) -> Ray:
    """The ray of one reading taken facing ``heading`` (absolute), ``None`` = no echo;
    ``margin`` (none: every reading is taken at its word) leaves the cells on either
    side of a nearby cell edge unmarked."""
    if reading is None:
        return Ray(heading, range_inches // cell_inches, False)
    inches = max(reading, 0)
    cells = inches // cell_inches + 1
    if margin is not None:
        into = inches % cell_inches
        near = min(margin.inches + margin.fraction * inches, cell_inches / 3)
        if into < near and cells > 1:
            return Ray(heading, cells - 2, False)  # the object may be a cell nearer
        if cell_inches - into < near:
            return Ray(heading, cells - 1, False)  # or a cell farther
    return Ray(heading, cells - 1, True)

