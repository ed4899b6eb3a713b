"""Arbitration strategies and the order of a cycle."""

from dataclasses import dataclass, field

import pytest

from collective.arbiter import Cycle, Proportional, WinnerTakeAll
from collective.blackboard import Blackboard


@dataclass
class Board:
    blackboard: Blackboard = field(default_factory=lambda: Blackboard("r1"))
    log: list[str] = field(default_factory=list)


@dataclass
class Rated:
    name: str
    rating: float

    def attention(self, board: Board) -> float:
        board.log.append(f"rate {self.name}")
        return self.rating

    def act(self, board: Board) -> None:
        board.log.append(f"act {self.name}")


@dataclass
class Stage:
    name: str

    def run(self, board: Board) -> None:
        board.log.append(f"run {self.name}")


def test_winner_take_all_picks_highest_and_ties_go_to_the_first_listed():
    wta = WinnerTakeAll()
    assert wta.choose({"a": 0.2, "b": 0.9, "c": 0.5}) == "b"
    assert wta.choose({"a": 0.5, "b": 0.5}) == "a"
    assert wta.choose({"b": 0.5, "a": 0.5}) == "b"
    assert wta.choose({"a": 0.0, "b": 0.0}) is None


def test_proportional_shares_cycles_by_attention():
    prop = Proportional()
    picks = [prop.choose({"avoid": 3.0, "explore": 1.0, "idle": 0.0}) for _ in range(400)]
    assert picks.count("avoid") == 300 and picks.count("explore") == 100 and "idle" not in picks
    assert Proportional().choose({"a": 0.0}) is None


def test_cycle_runs_sensors_first_winner_only_then_actuators_and_records_why():
    board = Board()
    cycle = Cycle([Stage("sensors")], [Rated("recognition", 1.0), Rated("mapping", 0.5)], [Stage("actuators")])
    decision = cycle.run(board)
    assert decision.winner == "recognition"
    assert board.log == ["run sensors", "rate recognition", "rate mapping", "act recognition", "run actuators"]
    assert board.blackboard.read("winner") == "recognition"
    assert board.blackboard.read("attention/mapping") == 0.5
    assert board.blackboard.read("attention/recognition") == 1.0


def test_cycle_with_no_attention_acts_nobody():
    board = Board()
    decision = Cycle([], [Rated("a", 0.0)], []).run(board)
    assert decision.winner is None and "act a" not in board.log
    assert board.blackboard.read("winner") is None and board.blackboard.entry("winner") is not None


def test_behavior_names_must_be_unique():
    with pytest.raises(ValueError, match="unique"):
        Cycle([Stage("x")], [Rated("x", 1.0)], [])


@pytest.mark.parametrize("rating", [float("nan"), float("inf"), -1.0, "high", None])
def test_a_rating_that_is_no_finite_number_of_0_or_more_is_an_error_naming_the_behavior(rating):
    board = Board()
    with pytest.raises(ValueError, match=r"behavior 'b' rated its attention (nan|inf|-1.0|'high'|None): a rating is"):
        Cycle([], [Rated("a", 0.5), Rated("b", rating)], []).run(board)
    assert "act a" not in board.log  # nobody acted on a broken decision
