"""A simulated robot body: the Body interface answered from the world and the models.

All robots of a team share one :class:`Physics` (where everyone really is), so a
sonar sees the other robots and nobody can drive into another.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

from collective.body import BodySpec, MoveResult
from collective.heading import SIDES, Heading, step
from collective.light import PEAK, added_light, in_sight
from collective.sim.models import NoiseModel
from collective.sim.world import World

#: Drive pulses a motion may take before the body gives up on it.
MAX_PULSES = 12
#: Raw reading of the light sensors in the simulated room, away from every target.
AMBIENT_LIGHT = 60


@dataclass
class Physics:
    """The true state of the world's robots: cell, heading and sub-cell offset (inches)."""

    world: World
    cells: list[tuple[int, int]] = field(default_factory=list)
    headings: list[Heading] = field(default_factory=list)
    offsets: list[tuple[float, float]] = field(default_factory=list)

    #: Bumped on every motion, so bodies can cache what they measured since.
    version: int = 0
    # Robots by row and by column (indices): a sonar looks only along its own line, so a
    # ping costs the same in a team of 2 or of 16. Kept by add and move.
    _rows: dict[int, set[int]] = field(default_factory=dict, repr=False)
    _cols: dict[int, set[int]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        for i, (x, y) in enumerate(self.cells):
            self._rows.setdefault(y, set()).add(i)
            self._cols.setdefault(x, set()).add(i)

    def add(self, x: int, y: int, heading: Heading) -> int:
        self.version += 1
        self.cells.append((x, y))
        self.headings.append(heading)
        self.offsets.append((0.0, 0.0))
        index = len(self.cells) - 1
        self._rows.setdefault(y, set()).add(index)
        self._cols.setdefault(x, set()).add(index)
        return index

    def move(self, index: int, cell: tuple[int, int]) -> None:
        """Put robot ``index`` on ``cell`` (the one way a robot's cell changes)."""
        x, y = self.cells[index]
        self._rows[y].discard(index)
        self._cols[x].discard(index)
        self.cells[index] = cell
        self._rows.setdefault(cell[1], set()).add(index)
        self._cols.setdefault(cell[0], set()).add(index)

    def occupied(self, cell: tuple[int, int], besides: int) -> bool:
        return any(self.cells[i] == cell for i in self._rows.get(cell[1], ()) if i != besides)

    def cells_to_obstacle(self, index: int, heading: Heading) -> int:
        """Cells along ``heading`` to the nearest wall or robot (1 = adjacent)."""
        x, y = self.cells[index]
        k = self.world.cells_to_wall(x, y, heading)
        if heading.dx:
            for i in self._rows.get(y, ()):
                d = (self.cells[i][0] - x) * heading.dx
                if 0 < d < k:
                    k = d
        else:
            for i in self._cols.get(x, ()):
                d = (self.cells[i][1] - y) * heading.dy
                if 0 < d < k:
                    k = d
        return k


class SimBody:
    """One robot's sensors and motors in the simulator."""

    def __init__(self, physics: Physics, index: int, noise: NoiseModel, rng: random.Random) -> None:
        self.physics, self.index, self.noise, self.rng = physics, index, noise, rng
        self.world = physics.world
        self.cell_in = physics.world.cell_inches
        self.range_in = physics.world.sonar_range_inches
        self._reach: dict[str, int] = {}
        self._reach_version = -1
        # Each photocell's bias is the robot's, not the run's: its own stream, so the
        # body's stream (and every run of the mapping task) stays what it was.
        self._light_bias = {side: random.Random(f"photocell/{index}/{side}").gauss(0.0, noise.light_bias_sd)
                            if noise.light_bias_sd else 0.0 for side in SIDES}

    def spec(self) -> BodySpec:
        """What this body is: its world's cell size, sonar reach and margin, and light reach."""
        w = self.world
        return BodySpec(self.cell_in, self.range_in, w.light_range_cells, w.sonar_margin_inches, w.sonar_margin_fraction)

    def _heading_of(self, side: str) -> Heading:
        return self.physics.headings[self.index].relative(side)

    def _cells_to_obstacle(self, side: str) -> int:
        # Sonar and light on a side both need this; nothing moves within one sensing.
        if self._reach_version != self.physics.version:
            self._reach, self._reach_version = {}, self.physics.version
        k = self._reach.get(side)
        if k is None:
            k = self._reach[side] = self.physics.cells_to_obstacle(self.index, self._heading_of(side))
        return k

    def sonar(self, side: str) -> int:
        heading = self._heading_of(side)
        k = self._cells_to_obstacle(side)
        ox, oy = self.physics.offsets[self.index]
        # The sonar sits at the robot's middle: half a cell to its own cell's edge.
        distance = (k - 1) * self.cell_in + self.cell_in / 2 - (ox * heading.dx + oy * heading.dy)
        n = self.noise
        if n.sonar_zero_p and self.rng.random() < n.sonar_zero_p:
            return 0
        if n.sonar_sd_inches or n.sonar_sd_fraction:
            distance += self.rng.gauss(0.0, n.sonar_sd_inches + n.sonar_sd_fraction * distance)
        reading = int(round(distance))
        if reading > self.range_in:
            return 0  # no echo: the SRF08 reports 0
        return max(reading, 1)

    def light(self, side: str) -> int:
        """Ambient light plus what every target in sight adds (:mod:`collective.light`)."""
        value = AMBIENT_LIGHT + self._light_bias[side]
        world = self.world
        if world.targets:
            axis, reach = self._heading_of(side), world.light_range_cells
            here = x, y = self.physics.cells[self.index]
            for tx, ty in world.targets:
                dx, dy = tx - x, ty - y
                if dx * dx + dy * dy <= reach * reach and in_sight(world.is_blocked, here, (tx, ty)):
                    value += added_light(dx, dy, axis, reach)
        n = self.noise
        if n.light_sd:
            z = self.rng.gauss(0.0, 1.0)
            value += n.light_sd * z
            if n.light_glint_z and z > n.light_glint_z:
                value += PEAK
        return max(0, min(255, int(round(value))))

    def compass(self) -> float:
        degrees = self.physics.headings[self.index].degrees
        if self.noise.compass_sd_degrees:
            degrees += self.rng.gauss(0.0, self.noise.compass_sd_degrees)
        return degrees % 360.0

    def _pulses(self) -> int:
        pulses = 1
        while self.noise.slip_p and pulses < MAX_PULSES and self.rng.random() < self.noise.slip_p:
            pulses += 1
        return pulses

    def forward(self, anchor: str | None) -> MoveResult:
        heading = self.physics.headings[self.index]
        target = step(self.physics.cells[self.index], heading)
        if self.world.is_blocked(*target):
            return MoveResult(False, 1, f"bumped into a wall at {target}")
        if self.physics.occupied(target, self.index):
            return MoveResult(False, 1, f"bumped into a robot at {target}")
        # Slips are caught by the anchor sonar and cost extra pulses; dead-reckoned
        # moves (no anchor in range) are trusted as made.
        pulses = self._pulses() if anchor else 1
        self.physics.version += 1
        self.physics.move(self.index, target)
        err = self.noise.stop_error_inches
        along = self.rng.uniform(-err, err) if err else 0.0
        ox, oy = self.physics.offsets[self.index]
        self.physics.offsets[self.index] = (along, oy) if heading.dx else (ox, along)
        return MoveResult(True, pulses)

    def turn(self, direction: int) -> MoveResult:
        heading = self.physics.headings[self.index]
        self.physics.version += 1
        self.physics.headings[self.index] = heading.right() if direction > 0 else heading.left()
        return MoveResult(True, self._pulses())

    def stop(self) -> None:
        """The simulated treads stop the moment a motion ends."""


def team_bodies(world: World, starts: list[tuple[int, int, Heading]], names: list[str], noise: NoiseModel,
                seed: int) -> tuple[Physics, list[SimBody]]:
    """The one way a simulated team's bodies are made: shared physics, one seeded stream per robot.

    Every robot's randomness is its own stream ``"<seed>/<name>"``, so adding a robot or
    running it in another process never changes what the others sense.
    """
    physics = Physics(world)
    for x, y, h in starts:
        physics.add(x, y, h)
    return physics, [SimBody(physics, i, noise, random.Random(f"{seed}/{name}")) for i, name in enumerate(names)]
