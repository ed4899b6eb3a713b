"""Arbitration: which behavior's commands are executed this cycle.

``WinnerTakeAll`` is the thesis's rule (3.2): only the behavior with the highest
attention acts. Ties go to the behavior listed first, so the behavior order a robot is
built with is its documented priority. Nobody acts when every rating is zero.

``Proportional`` is Xu and Van Brussel's time-sharing: over a run of cycles each
behavior acts in a share of cycles equal to its share of the total attention. It is
deterministic (a deficit counter, not a lottery), so runs stay reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import isfinite
from typing import Generic, Protocol, Sequence, TypeVar

from collective.behavior import Behavior, Manager
from collective.blackboard import Blackboard


class HasBlackboard(Protocol):
    """Any board type a cycle can run over: it exposes the robot's blackboard."""

    blackboard: Blackboard


B = TypeVar("B", bound=HasBlackboard)


@dataclass(frozen=True, slots=True)
class Decision:
    """The outcome of one arbitration: the ratings and who (if anyone) acts."""

    ratings: dict[str, float]
    winner: str | None


class Arbiter(Protocol):
    """Chooses the acting behavior from the ratings, in the behaviors' listed order."""

    name: str

    def choose(self, ratings: dict[str, float]) -> str | None: ...


class WinnerTakeAll:
    """Highest attention acts; ties go to the earliest-listed behavior."""

    name = "winner-take-all"

    def choose(self, ratings: dict[str, float]) -> str | None:
        best, best_rating = None, 0.0
        for name, rating in ratings.items():  # dicts keep the behaviors' listed order
            if rating > best_rating:
                best, best_rating = name, rating
        return best


@dataclass
class Proportional:
    """Each behavior acts in a share of cycles proportional to its attention."""

    name: str = "proportional"
    credit: dict[str, float] = field(default_factory=dict)

    def choose(self, ratings: dict[str, float]) -> str | None:
        total = sum(r for r in ratings.values() if r > 0)
        if total <= 0:
            return None
        for name, rating in ratings.items():
            self.credit[name] = self.credit.get(name, 0.0) + max(rating, 0.0) / total
        best = max((n for n in ratings if ratings[n] > 0), key=lambda n: self.credit[n])
        self.credit[best] -= 1.0
        return best


ARBITERS = {"winner-take-all": WinnerTakeAll, "proportional": Proportional}


@dataclass
class Cycle(Generic[B]):
    """One control cycle: sensor managers, rated behaviors through the arbiter, actuators.

    Names must be unique; the rated behaviors' order is their tie-break priority.
    """

    sensors: Sequence[Manager[B]]
    behaviors: Sequence[Behavior[B]]
    actuators: Sequence[Manager[B]]
    arbiter: Arbiter = field(default_factory=WinnerTakeAll)

    def __post_init__(self) -> None:
        names = [s.name for s in (*self.sensors, *self.behaviors, *self.actuators)]
        if len(set(names)) != len(names):
            raise ValueError(f"behavior names must be unique, got {names}")
        self._by_name = {b.name: b for b in self.behaviors}
        self._paths = {b.name: f"attention/{b.name}" for b in self.behaviors}

    def decide(self, board: B) -> Decision:
        """Rate every behavior and pick the winner, without acting."""
        ratings: dict[str, float] = {}
        for b in self.behaviors:
            said = b.attention(board)
            try:
                rating = float(said)
            except (TypeError, ValueError):
                rating = float("nan")
            # nan never wins nor loses, and a share below nothing is no share: a bug, said,
            # not a silent idle
            if not (isfinite(rating) and rating >= 0):
                raise ValueError(f"behavior {b.name!r} rated its attention {said!r}: a rating is a finite number, "
                                 "0 or more")
            ratings[b.name] = rating
        return Decision(ratings, self.arbiter.choose(ratings))

    def run(self, board: B) -> Decision:
        """Run one full cycle and return the arbitration that happened in it.

        The ratings and the winner go on the blackboard (``attention/<name>``,
        ``winner``; rewritten when they change) so a person can see why the robot did
        what it did.
        """
        for s in self.sensors:
            s.run(board)
        decision = self.decide(board)
        bb = board.blackboard
        for name, rating in decision.ratings.items():
            bb.update(self._paths[name], rating, "arbiter")
        bb.update("winner", decision.winner, "arbiter")
        if decision.winner is not None:
            self._by_name[decision.winner].act(board)
        for a in self.actuators:
            a.run(board)
        return decision
