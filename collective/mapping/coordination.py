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

When every reachable stand is somebody else's, the robot stands by: it drives a few
cells toward the nearest of them (:data:`DRIFT`), then holds still, not done, and
looks again when the claims change (the end-game: the robot nearest each
remaining pocket takes it and the others stop). README, "The mapping task".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Collection, NamedTuple, Sequence

import numpy as np

from collective.grid import EMPTY, OccupancyGrid
from collective.heading import Heading, step
from collective.mapping.frontier import Planner, Reach

Cell = tuple[int, int]
#: A stand this close (Manhattan) to a better claim is that claimant's business.
CLAIM_NEAR = 3
#: Beyond CLAIM_NEAR the discount falls linearly, to nothing at this distance.
CLAIM_FAR = 10
#: What an undiscounted stand is worth, in steps of travel. Eight rather than ten: over
#: the team bench worlds (README, "Coordinated exploration") sixteen robots took 2% fewer
#: steps on average over three seeds, four and eight as many or fewer (over seeds 1-10,
#: 1.285 of one robot's steps x N against 1.292 for ten and 1.305 for six); seven
#: measured worse (3-7%), since a utility in sevenths times seven ties with whole step
#: counts.
GAIN = 8
#: The first search is a numpy wave this many cycles out, stopping at the first stand
#: (most frontiers are a few cells away); then graph searches of a radius growing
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
#: A claim's discount runs over this many cells, in whole sevenths.
_SPAN = CLAIM_FAR - CLAIM_NEAR


class Claim(NamedTuple):
    """A teammate's claim: the stand it is going for and the steps it still has to go.

    A named tuple rather than a frozen dataclass: every robot reads every teammate's
    claim every cycle, and a tuple is made several times faster."""

    robot: str
    cell: Cell
    steps: int

    def beats(self, steps: np.ndarray, robot: str) -> np.ndarray:
        """Where this claim comes first against ``robot`` arriving in ``steps``."""
        return (self.steps < steps) | ((self.steps == steps) & (self.robot < robot))


def is_claim(value: Any, bound: int = 1 << 20) -> str | None:
    """Why ``value`` is not a claim (``[x, y, steps]`` within ``±bound``, or ``None``)."""
    if value is None:
        return None
    if isinstance(value, list) and len(value) == 3 and all(type(v) is int for v in value) \
            and max(abs(value[0]), abs(value[1])) <= bound and 0 <= value[2] <= 16 * bound * bound:
        return None
    return f"{value!r} is not [x, y, steps] within ±{bound}"


def read_claim(robot: str, value: Any) -> Claim | None:
    """A teammate's ``claim`` entry as a :class:`Claim` (``None``: no claim or not one).

    The board checked the entry against :func:`is_claim` before storing it (the mapping
    schema), so only its shape is looked at here, as every robot does every cycle.
    """
    if not isinstance(value, list) or len(value) != 3:
        return None
    return Claim(robot, (value[0], value[1]), value[2])


def _discounts(xs: np.ndarray, ys: np.ndarray, claims: Sequence[Claim]) -> np.ndarray:
    """Per stand (rows) and claim (columns), the claim's discount in sevenths (whole
    numbers, so that sums are exact): all of it within CLAIM_NEAR, none at CLAIM_FAR."""
    cx = np.array([c.cell[0] for c in claims])
    cy = np.array([c.cell[1] for c in claims])
    d = np.abs(xs[:, None] - cx) + np.abs(ys[:, None] - cy)
    return np.clip(CLAIM_FAR - d, 0, _SPAN)


def worth(xs: np.ndarray, ys: np.ndarray, steps: np.ndarray, claims: Sequence[Claim], robot: str) -> np.ndarray:
    """Each stand's utility in [0, 1] for ``robot``, which would get there in ``steps``."""
    if not claims:
        return np.ones(len(xs))
    ahead = np.array([c.steps for c in claims])
    lower = np.array([c.robot < robot for c in claims])
    beats = (ahead < steps[:, None]) | ((ahead == steps[:, None]) & lower)
    return np.maximum(_SPAN - (_discounts(xs, ys, claims) * beats).sum(axis=1), 0) / _SPAN


def bound_beyond(xs: np.ndarray, ys: np.ndarray, here: Cell, farther: int,
                 claims: Sequence[Claim]) -> tuple[np.ndarray, np.ndarray]:
    """The most (utility minus cost, as :func:`choose` counts it) each of the stands
    ``xs``, ``ys`` could be worth to a robot at ``here``, if each is more than ``farther``
    cycles away (``-inf``: nothing), and the fewest cycles each can take.

    A stand takes at least its Manhattan distance, and ``farther`` + 1, to reach; a claim
    whose claimant has fewer steps than that to go comes first there whatever the robot's
    real way, so its discount is certain. This bound lets a search stop as soon as no
    stand beyond it can do better, instead of growing to the whole map, skip radii that
    reach no stand that could, and lets a robot whose every stand is surely a teammate's
    stand by without searching at all.
    """
    low = np.maximum(np.abs(xs - here[0]) + np.abs(ys - here[1]), farther + 1)
    utility = np.full(len(xs), float(_SPAN))
    if claims:
        sure = np.array([c.steps for c in claims]) < low[:, None]
        utility -= (_discounts(xs, ys, claims) * sure).sum(axis=1)
    return np.where(utility > 0, GAIN * utility / _SPAN - low, -np.inf), low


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
           claims: Sequence[Claim], blocked: Collection[Cell] = ()) -> Choice:
    """The stand of highest worth minus distance, searching no farther than it must.

    A stand with nothing discounting it one cycle away (ahead), or two (beside), is the
    best there can be: it is taken without a search, as after most sonar readings.
    """
    for side, cycles in ((heading, 1), (heading.left(), 2), (heading.right(), 2)):
        cell = step(here, side)
        if view.get(*cell) == EMPTY and planner.is_stand(view, cell, blocked) \
                and worth(np.array([cell[0]]), np.array([cell[1]]), np.array([float(cycles)]), claims, robot)[0] >= 1:
            return Choice(cell, [cell])
    stands: tuple[np.ndarray, np.ndarray] | None = None  # every stand of the map, when first needed
    limit = SEARCH_FROM
    found = planner.near(view, here, heading, NEAR, blocked)
    while True:
        xs, ys, steps = found.reached_stands()
        target, best = None, -np.inf
        if len(xs):
            utility = worth(xs, ys, steps, claims, robot)
            value = np.where(utility > 0, GAIN * utility - steps, -np.inf)
            i = int(np.argmax(value))
            if value[i] > -np.inf:
                target, best = (int(xs[i]), int(ys[i])), value[i]
        if found.complete:
            return Choice(target, found.path(target)) if target else _stand_by(found, xs, ys, steps)
        if target is not None and best >= GAIN - found.limit - 1:
            return Choice(target, found.path(target))  # no stand beyond can do better
        if stands is None:
            stands = planner.stands(view)
        far = ~found.reached(*stands)
        bound, low = bound_beyond(stands[0][far], stands[1][far], here, found.limit, claims)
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
