"""Which frontier a robot goes for: utility minus cost, discounted near teammates' claims.

After Burgard, Moors, Stachniss and Schneider (2005, "Coordinated multi-robot
exploration"): every frontier stand is worth :data:`GAIN` steps of travel, less a
discount for each teammate's claim near it; a robot takes the stand of highest worth
minus its distance. A robot publishes what it goes for as its ``claim``:
``[x, y, steps]``, the stand and the steps it still has to go, kept current as it
drives. A claim only discounts stands for robots that would get there later than the
claimant gets to its own (fewer steps wins, then the lower name): the nearest robot
takes each pocket, and a farther one that had claimed it gives it up when it sees the
nearer robot's claim. Only live teammates' claims count (``team/alive``), so the claims
of a dead or silent robot lapse with its liveliness.

A stand also loses :data:`RIVAL_COST` for each working teammate that may be nearer to
it than the robot, wherever that teammate is going, after Bautin, Simonin and
Charpillet (2012, "MinPos: a novel frontier allocation algorithm for multi-robot
exploration"): a robot prefers the frontiers it is the nearest robot to, so a team fans
out over the map instead of every robot taking the stand nearest to itself.

When every reachable stand is somebody else's, the robot stands by: it drives a few
cells toward the nearest of them (:data:`DRIFT`), then holds still, not done, and
looks again when the claims change (the end-game: the robot nearest each
remaining pocket takes it and the others stop). README, "The mapping task".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Collection, Iterable, Iterator, NamedTuple

import numpy as np

from collective.grid import EMPTY, OccupancyGrid
from collective.heading import Heading, step
from collective.mapping.frontier import Planner, Reach

Cell = tuple[int, int]
#: No teammate's cell: a (0, 2) array of them (read-only: it is a shared default).
NO_RIVALS = np.zeros((0, 2), dtype=int)
NO_RIVALS.flags.writeable = False
#: A stand this close (Manhattan) to a better claim is that claimant's business.
CLAIM_NEAR = 3
#: Beyond CLAIM_NEAR the discount falls linearly, to nothing at this distance.
CLAIM_FAR = 10
#: What an undiscounted stand is worth, in steps of travel. Six: with the rivals' cost
#: below, ``collective bench team --noise none`` on the set of docs/scaling.md (seeds
#: 1-10) gave 1.059, 1.148 and 1.237 of one robot's steps x N for 4, 8 and 16 robots,
#: against 1.066, 1.150 and 1.240 with eight (and in teams of eight, 1.148 against
#: 1.152 for ten), before the shortcut in :func:`choose` was mended. Without the
#: perimeter split six was worse at sixteen robots (1.289 against 1.273), and without
#: the rivals' cost eight measured best; seven measured worse then (3-7%), since a
#: utility in sevenths times seven ties with whole step counts.
GAIN = 6
#: The first search is a wave this many cycles out, stopping at the first stand
#: (most frontiers are a few cells away); then waves over boxes of a radius growing
#: SEARCH_GROWTH-fold from SEARCH_FROM, until no farther stand can do better (doubling:
#: the last box is at most four times the area it needed, against nine for tripling).
NEAR = 6
SEARCH_FROM = 18
SEARCH_GROWTH = 2
#: Cells a robot standing by drives toward the nearest stand (a teammate's) before it
#: holds still: nearer when the claimant gives it up or finds more there. Three: with
#: ``collective bench team --noise none`` on the set of docs/scaling.md, sixteen robots
#: took 1.246 of one robot's steps x N with seed 1 (1.265 holding still; 2 and 5 cells
#: 1.245 and 1.246, the whole way 1.254, stopping a cell short of the stand 1.255), and
#: 1.285 over seeds 1-10 (1.295 holding still); fewer robots seldom stand by, and took
#: about the same steps.
DRIFT = 3
#: What a stand loses, in steps of travel, for each working teammate that may be nearer
#: to it: one whose Manhattan distance to it (the fewest cycles its way could take) is
#: less than the robot's cycles there.
RIVAL_COST = 24
#: A claim's discount runs over this many cells, in whole sevenths.
_SPAN = CLAIM_FAR - CLAIM_NEAR


class Claim(NamedTuple):
    """A teammate's claim: the stand it is going for and the steps it still has to go.

    A named tuple rather than a frozen dataclass: every robot reads every teammate's
    claim every cycle, and a tuple is made several times faster."""

    robot: str
    cell: Cell
    steps: int

    def beats(self, steps: int, robot: str) -> bool:
        """Whether this claim comes first against ``robot`` arriving in ``steps`` (fewer
        steps wins, then the lower name; :meth:`Claims.order` weighs many stands at once)."""
        return self.steps < steps or (self.steps == steps and self.robot < robot)


def read_claim(robot: str, value: Any) -> Claim | None:
    """A teammate's ``claim`` entry as a :class:`Claim` (``None``: no claim or not one).

    The board checked the entry against
    :func:`~collective.mapping.declarations.is_claim` before storing it (the mapping
    schema), so only its shape is looked at here, as every robot does every cycle.
    """
    if not isinstance(value, list) or len(value) != 3:
        return None
    return Claim(robot, (value[0], value[1]), value[2])


class Claims:
    """Teammates' claims, and their cells, steps and robots as arrays (made when first
    weighed against stands, then kept for every search of the cycle; README,
    "Coordinated exploration")."""

    __slots__ = ("items", "_arrays", "_order")

    def __init__(self, claims: Iterable[Claim] = ()) -> None:
        self.items = tuple(claims)
        self._arrays: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._order: tuple[str, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self) -> Iterator[Claim]:
        return iter(self.items)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The claims' x, y, steps and robots, one array each."""
        if self._arrays is None:
            items = self.items
            self._arrays = (np.array([c.cell[0] for c in items], dtype=int),
                            np.array([c.cell[1] for c in items], dtype=int),
                            np.array([c.steps for c in items], dtype=int),
                            np.array([c.robot for c in items], dtype=str))
        return self._arrays

    def order(self, robot: str) -> np.ndarray:
        """Per claim, twice its steps, plus one unless its robot's name comes before
        ``robot``'s: the claim comes first against ``robot`` arriving in ``steps`` (a whole
        number of cycles, as every search counts them) exactly where this is less than
        ``2 * steps + 1`` (fewer steps wins, then the lower name; one comparison where
        :meth:`Claim.beats` makes three)."""
        if self._order is None or self._order[0] != robot:
            _, _, ahead, robots = self.arrays()
            self._order = (robot, 2 * ahead + (robots >= robot))
        return self._order[1]


def as_claims(claims: Claims | Iterable[Claim]) -> Claims:
    """``claims`` as :class:`Claims` (made from a plain sequence of :class:`Claim`)."""
    return claims if isinstance(claims, Claims) else Claims(claims)


def _discounts(xs: np.ndarray, ys: np.ndarray, claims: Claims) -> np.ndarray:
    """Per stand (rows) and claim (columns), the claim's discount in sevenths (whole
    numbers, so that sums are exact): all of it within CLAIM_NEAR, none at CLAIM_FAR."""
    cx, cy, _, _ = claims.arrays()
    d = np.abs(xs[:, None] - cx) + np.abs(ys[:, None] - cy)
    return np.minimum(np.maximum(CLAIM_FAR - d, 0), _SPAN)  # np.clip, without its wrapper's checks


def worth(xs: np.ndarray, ys: np.ndarray, steps: np.ndarray, claims: Claims | Iterable[Claim],
          robot: str) -> np.ndarray:
    """Each stand's utility in [0, 1] for ``robot``, which would get there in ``steps``."""
    claims = as_claims(claims)
    if not len(claims):
        return np.ones(len(xs))
    beats = claims.order(robot) < (2 * steps + 1)[:, None]
    return np.maximum(_SPAN - (_discounts(xs, ys, claims) * beats).sum(axis=1), 0) / _SPAN


def rivals_nearer(xs: np.ndarray, ys: np.ndarray, steps: np.ndarray, rivals: np.ndarray) -> np.ndarray:
    """Per stand, how many of the teammates at ``rivals`` (cells, one a row) may get there
    in fewer than ``steps`` cycles: their Manhattan distance to it is less."""
    if not len(rivals):
        return np.zeros(len(xs), dtype=int)
    near = np.abs(xs[:, None] - rivals[:, 0]) + np.abs(ys[:, None] - rivals[:, 1])
    return (near < steps[:, None]).sum(axis=1)


def value(xs: np.ndarray, ys: np.ndarray, steps: np.ndarray, claims: Claims | Iterable[Claim],
          rivals: np.ndarray, robot: str) -> np.ndarray:
    """What going for each stand is worth to ``robot``, which would get there in ``steps``,
    in steps of travel: its utility less the cycles there and :data:`RIVAL_COST` per
    teammate that may be nearer (``-inf``: a teammate's claim takes it all)."""
    utility = worth(xs, ys, steps, claims, robot)
    return np.where(utility > 0, GAIN * utility - steps - RIVAL_COST * rivals_nearer(xs, ys, steps, rivals),
                    -np.inf)


def bound_beyond(xs: np.ndarray, ys: np.ndarray, here: Cell, farther: int,
                 claims: Claims | Iterable[Claim], rivals: np.ndarray = NO_RIVALS,
                 above: float = -np.inf) -> tuple[np.ndarray, np.ndarray]:
    """The most (utility minus cost, as :func:`choose` counts it) each of the stands
    ``xs``, ``ys`` could be worth to a robot at ``here``, if each is more than ``farther``
    cycles away (``-inf``: nothing), and the fewest cycles each can take.

    A stand takes at least its Manhattan distance, and ``farther`` + 1, to reach; a claim
    whose claimant has fewer steps than that to go comes first there whatever the robot's
    real way, so its discount is certain. This bound lets a search stop as soon as no
    stand beyond it can do better, instead of growing to the whole map, skip radii that
    reach no stand that could, and lets a robot whose every stand is surely a teammate's
    stand by without searching at all. So is a teammate nearer than that fewest: it is
    nearer than the robot's real way.

    A stand that could not be worth more than ``above`` even undiscounted (``GAIN``
    less its fewest cycles) is given ``-inf`` without weighing the claims: a search
    that has found a stand worth ``above`` asks only which stands could beat it, and
    on a big map those are a few of many.
    """
    low = np.maximum(np.abs(xs - here[0]) + np.abs(ys - here[1]), farther + 1)
    if above > -np.inf:
        hopeful = GAIN - low > above
        bound = np.full(len(xs), -np.inf)
        bound[hopeful] = bound_beyond(xs[hopeful], ys[hopeful], here, farther, claims, rivals)[0]
        return bound, low
    utility = np.full(len(xs), float(_SPAN))
    claims = as_claims(claims)
    if len(claims):
        sure = claims.arrays()[2] < low[:, None]
        utility -= (_discounts(xs, ys, claims) * sure).sum(axis=1)
    most = GAIN * utility / _SPAN - low - RIVAL_COST * rivals_nearer(xs, ys, low, rivals)
    return np.where(utility > 0, most, -np.inf), low


@dataclass
class Choice:
    """What a robot should do: go for ``target`` along ``path``, stand by, or nothing is left."""

    target: Cell | None
    path: list[Cell]
    #: Reachable stands exist but every one is a teammate's (the robot stands by).
    standby: bool = False


def _stand_by(found: Reach, xs: np.ndarray, ys: np.ndarray, steps: np.ndarray) -> Choice:
    """Standing by, with the first cells of the way to the nearest stand the search
    reached (a teammate's, or none): the robot drifts that far toward it, so that it
    is near when the claimant gives it up or what it finds there opens more."""
    if not len(xs):
        return Choice(None, [], standby=False)
    i = int(np.argmin(steps))
    return Choice(None, found.path((int(xs[i]), int(ys[i])))[:DRIFT], standby=True)


def choose(planner: Planner, view: OccupancyGrid, here: Cell, heading: Heading, robot: str,
           claims: Claims | Iterable[Claim], blocked: Collection[Cell] = (),
           rivals: np.ndarray = NO_RIVALS) -> Choice:
    """The stand of highest :func:`value`, searching no farther than it must; ``rivals``
    are the working teammates' cells.

    Every stand but the cells ahead (one cycle away) and beside (two) takes two cycles
    or more, so it is worth ``GAIN - 2`` at most: the best of those three, when it is
    worth that much, is taken without a search, as after most sonar readings.
    """
    claims = as_claims(claims)
    nearest = [(c, cycles) for side, cycles in ((heading, 1), (heading.left(), 2), (heading.right(), 2))
               if view.get(*(c := step(here, side))) == EMPTY and planner.is_stand(view, c, blocked)]
    if nearest:
        values = value(np.array([c[0] for c, _ in nearest]), np.array([c[1] for c, _ in nearest]),
                       np.array([cycles for _, cycles in nearest]), claims, rivals, robot)
        i = int(np.argmax(values))
        if values[i] >= GAIN - 2:
            return Choice(nearest[i][0], [nearest[i][0]])
    stands: tuple[np.ndarray, np.ndarray] | None = None  # every stand of the map, when first needed
    limit = SEARCH_FROM
    found = planner.near(view, here, heading, NEAR, blocked)
    while True:
        xs, ys, steps = found.reached_stands()
        target, best = None, -np.inf
        if len(xs):
            values = value(xs, ys, steps, claims, rivals, robot)
            i = int(np.argmax(values))
            if values[i] > -np.inf:
                target, best = (int(xs[i]), int(ys[i])), values[i]
        if found.complete:
            return Choice(target, found.path(target)) if target else _stand_by(found, xs, ys, steps)
        if target is not None and best >= GAIN - found.limit - 1:
            return Choice(target, found.path(target))  # no stand beyond can do better
        if stands is None:
            stands = planner.stands(view)
        far = ~found.reached(*stands)
        bound, low = bound_beyond(stands[0][far], stands[1][far], here, found.limit, claims, rivals, best)
        better = bound > best
        if not better.any():
            if target is not None:
                return Choice(target, found.path(target))
            # Every stand left is surely a teammate's: stand by (none at all: nothing is left).
            return _stand_by(found, xs, ys, steps) if len(xs) else Choice(None, [], standby=bool(far.any()))
        while limit < low[better].min():
            limit *= SEARCH_GROWTH  # a search that reaches no stand that could do better is no use
        found = planner.reach(view, here, heading, limit, blocked)
        limit *= SEARCH_GROWTH
