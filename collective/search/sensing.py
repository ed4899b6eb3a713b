"""Light sensing: every cycle, the four light readings into knowledge on the board.

It runs after sensor management (which puts the raw readings on the board as
``light/<side>``) and the map builder, with no rating, like the map builder: it issues
no command. In order:

1. **What known targets add.** The light every target the team has confirmed adds to
   each side (the model of :mod:`collective.light`, on the team map) is taken out, so a
   located target is not seen as a new one.
2. **Baseline.** Each photocell reads its own ambient level (the parts differ); its
   baseline is the median of its last :data:`WINDOW` dark readings (:class:`Baseline`).
   The *excess* is a reading above its baseline.
3. **Estimate.** A side whose excess reaches :data:`QUIET` sees something. All four sides
   lit by half a target or more: the light is on the robot's own cell. Otherwise the
   brightest side and the brighter of its two neighbours give the light's bearing (in
   the model, their excesses are ``A cos a`` and ``A sin a``) and its brightness ``A``
   the distance (``A = PEAK (1 - d / (R + 1))``), hence a cell.
4. **Searched.** A known-empty cell within :attr:`~SearchBoard.search_radius`, in sight,
   whose sides (the sensors that would see a target there) are all quiet, is searched:
   at that range any target at any bearing would have lit them past :data:`QUIET`.
5. **Sightings.** An estimate nobody has a sighting for (within two cells) becomes an
   own sighting; while homing in, estimates near the pursued sighting update it. The strong ones
   (clean, within :data:`STRONG` cells; see :func:`locate`) are kept for confirmation,
   homing in or not: a robot passing by a light a teammate is homing in on settles it.
"""

from __future__ import annotations

import bisect
import math
from collections import deque

from collective.grid import EMPTY
from collective.heading import SIDES, Heading
from collective.light import PEAK, added_light, disk, facing_sides, in_sight
from collective.search.board import Cell, Estimate, SearchBoard, chebyshev

#: Raw units above its baseline a side must stay under to see nothing: five standard
#: deviations of the SRF08's light noise (about 3 units, README "Simulation").
QUIET = 15
#: The SRF08's light register is one byte: a reading this high may hide any more light.
SATURATED = 255
#: Readings per side the baseline is the median of.
WINDOW = 101
#: An estimate this close (cells) is precise enough to confirm a target with.
STRONG = 2.5
#: A new estimate within this many cells (Chebyshev) of an open sighting is that sighting's light.
SAME_LIGHT = 2
#: An estimate within this many cells of the light being homed in on refines its sighting
#: (estimates from afar are a cell or two out); one farther off is another light.
ASSOCIATE = 3
#: Cycles a robot ignores light near a sighting it dismissed (a light it could not settle
#: is not chased round and round; if it is a target, it is seen again later).
DISMISSED_MEMORY = 40
_LIGHT = {side: f"light/{side}" for side in SIDES}


class Baseline:
    """One photocell's ambient level: the median of its recent dark readings.

    A reading counts as dark when it is below the level plus :data:`QUIET`; a lit one
    never moves the level, however long the robot stays by a light. Before its first
    dark reading a photocell goes by ``seed``: the lowest level of the robot's other
    photocells, or before any has one the darkest of the four first readings (one target
    rarely lights all four sides, so a robot started near one does not take its light
    for the room's).
    """

    def __init__(self, window: int = WINDOW) -> None:
        self._recent: deque[float] = deque(maxlen=window)
        self._sorted: list[float] = []

    @property
    def seen(self) -> bool:
        """Whether this photocell has taken a dark reading yet."""
        return bool(self._sorted)

    def level(self, seed: float) -> float:
        """The ambient level now (``seed`` before any dark reading)."""
        return self._sorted[(len(self._sorted) - 1) // 2] if self._sorted else seed

    def take(self, reading: float, level: float) -> None:
        """Take in a reading, if it is dark by ``level``."""
        if reading >= level + QUIET:
            return
        if len(self._recent) == self._recent.maxlen:
            del self._sorted[bisect.bisect_left(self._sorted, self._recent[0])]
        self._recent.append(reading)
        bisect.insort(self._sorted, reading)


def locate(excess: dict[str, float], here: Cell, heading: Heading, range_cells: int,
           saturated: frozenset[str] | set[str] = frozenset()) -> Estimate | None:
    """Where a target must be for these excesses (``None`` when every side is quiet).

    A ``saturated`` side (a full byte) may be brighter than it says: it counts as lit, and
    never makes an estimate clean but for the own cell. The estimate is *clean* when one
    target, and only one, can explain the brightest
    light: all four sides lit by half a target or more (it is on this cell), or one side
    lit no more than a target a cell away can light it and both its neighbours quiet (it
    is straight out on that side, as far as the brightness says). Two lights at an angle,
    or a misread brighter than any one target, give a bearing to home in on but never a
    clean estimate.
    """
    lit = {s: v for s, v in excess.items() if v >= QUIET or s in saturated}
    if not lit:
        return None
    if all(excess[s] >= PEAK / 2 or s in saturated for s in SIDES) and len(saturated) < len(SIDES):
        return Estimate(here, 0.0, min(1.0, min(excess[s] for s in SIDES if s not in saturated) / PEAK),
                        on_cell=True, clean=True)
    side = max(lit, key=lambda s: lit[s])
    i = SIDES.index(side)
    near = max((SIDES[(i + 1) % 4], SIDES[(i + 3) % 4]), key=lambda s: lit.get(s, 0.0))
    a, b = lit[side], lit.get(near, 0.0)
    amplitude, bearing = math.hypot(a, b), math.atan2(b, a)
    # Not lit all round, so not on this cell: at least a cell away.
    distance = min(float(range_cells), max(1.0, (range_cells + 1) * (1.0 - amplitude / PEAK)))
    hs, hn = heading.relative(side), heading.relative(near)
    fx = distance * (math.cos(bearing) * hs.dx + math.sin(bearing) * hn.dx)
    fy = distance * (math.cos(bearing) * hs.dy + math.sin(bearing) * hn.dy)
    # Straight out on ``side`` when its neighbours are dark: light on the opposite side is
    # another target's, behind, and adds nothing to this side.
    clean = b == 0.0 and SIDES[(i + 3) % 4] not in lit and side not in saturated \
        and a <= PEAK * range_cells / (range_cells + 1) + QUIET
    return Estimate((here[0] + round(fx), here[1] + round(fy)), distance, min(1.0, amplitude / PEAK), clean=clean)


class LightSensing:
    """The light readings into excesses, an estimate, searched cells and sightings."""

    name = "light"

    def __init__(self) -> None:
        self.baselines = {side: Baseline() for side in SIDES}
        self._first: float | None = None

    def run(self, board: SearchBoard) -> None:
        board.steps += 1
        bb = board.blackboard
        here, heading, reach = board.cell, board.heading, board.light_range
        known = [t for t in board.target_cells()
                 if (t[0] - here[0]) ** 2 + (t[1] - here[1]) ** 2 <= reach * reach
                 and in_sight(board.light_blocked, here, t)]
        residuals = {}
        saturated = set()
        for side in SIDES:
            raw = bb.read(_LIGHT[side])
            if raw is None:
                return  # a side without a reading: nothing to conclude this cycle
            if raw >= SATURATED:
                saturated.add(side)
            axis = heading.relative(side)
            residuals[side] = raw - sum(added_light(t[0] - here[0], t[1] - here[1], axis, reach) for t in known)
        if self._first is None:
            self._first = min(residuals.values())
        known = [b.level(0.0) for b in self.baselines.values() if b.seen]
        seed = min(known) if known else self._first
        excess = {}
        for side, residual in residuals.items():
            level = self.baselines[side].level(seed)
            self.baselines[side].take(residual, level)
            excess[side] = residual - level
        board.excess = excess
        estimate = board.estimate = locate(excess, here, heading, reach, saturated)
        bb.update("estimate", None if estimate is None else
                  [estimate.cell[0], estimate.cell[1], round(estimate.distance, 2)], self.name)
        # A saturated side may hide more light than the known targets': it is never dark.
        quiet = {s for s, v in excess.items() if v < QUIET and s not in saturated}
        self._mark_searched(board, quiet)
        if estimate is not None:
            self._note(board, estimate)
        self._follow_pursuit(board, quiet)

    @staticmethod
    def _mark_searched(board: SearchBoard, quiet: set[str]) -> None:
        here, heading, view, searched = board.cell, board.heading, board.map.view, board.searched
        for dx, dy in disk(board.search_radius):
            cell = (here[0] + dx, here[1] + dy)
            if cell in searched or view.get(*cell) != EMPTY:
                continue
            if all(s in quiet for s in facing_sides(dx, dy, heading)) and in_sight(board.not_clear, here, cell):
                searched.mark(cell)

    def _note(self, board: SearchBoard, estimate: Estimate) -> None:
        """A light nobody has a sighting for becomes one; a pursued light keeps its sighting current."""
        if estimate.clean and estimate.distance <= STRONG:
            board.strong.append((board.steps, board.cell, estimate))
            del board.strong[:-4]
        pursued = board.sightings.get(board.pursuit or "")
        if pursued is not None and chebyshev(pursued.cell, estimate.cell) <= ASSOCIATE:
            board.update_sighting(pursued, self.name, estimate.cell, estimate.confidence)
            return
        recent = [s.cell for s, at in board.dismissed if board.steps - at <= DISMISSED_MEMORY]
        if all(chebyshev(c, estimate.cell) > SAME_LIGHT for c in [*(s.cell for s in board.open_sightings()), *recent]):
            board.post_sighting(estimate.cell, estimate.confidence, writer=self.name)

    @staticmethod
    def _follow_pursuit(board: SearchBoard, quiet: set[str]) -> None:
        """Count the cycles the pursued light's cell has been dark: the sides facing it quiet,
        and it surely in sight (every cell between known empty) or a wall."""
        pursued = board.sightings.get(board.pursuit or "")
        if pursued is None:
            return
        board.pursuit_steps += 1
        (x, y), here = pursued.cell, board.cell
        dx, dy = x - here[0], y - here[1]
        dark = dx * dx + dy * dy <= board.search_radius ** 2 \
            and all(s in quiet for s in facing_sides(dx, dy, board.heading)) \
            and (board.light_blocked(x, y) or in_sight(board.not_clear, here, (x, y)))  # no target stands in a wall
        board.dark = board.dark + 1 if dark else 0
