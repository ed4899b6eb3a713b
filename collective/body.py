"""The Body interface: what the mapping task needs from a robot's hardware.

A body has four sonars and four light sensors on its sides (``front``, ``right``,
``back``, ``left``), a compass, and three motions: forward one cell, a 90-degree turn,
stop. The simulator's body and the BrainStem body both implement it, so the behaviors
above never know which one they drive.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


class BodyError(RuntimeError):
    """A body could not sense or move: its hardware (or its link to it) failed, or it was stopped."""


@dataclass(frozen=True, slots=True)
class MoveResult:
    """How a motion went: whether it completed, how many drive pulses it took, and why not."""

    ok: bool
    pulses: int = 1
    detail: str = ""


class Body(Protocol):
    """A robot's sensors and motors, one call per reading or motion."""

    def sonar(self, side: str) -> int:
        """Range to the nearest object on ``side`` in whole inches; 0 = no echo or a misread."""
        ...

    def light(self, side: str) -> int:
        """Raw light intensity on ``side``."""
        ...

    def compass(self) -> float:
        """Bearing in degrees, 0 = north, clockwise."""
        ...

    def forward(self, anchor: str | None) -> MoveResult:
        """Drive one cell forward, measuring progress on the ``anchor`` sonar (or dead-reckoning)."""
        ...

    def turn(self, direction: int) -> MoveResult:
        """Turn 90 degrees: +1 right (clockwise), -1 left, checked against the compass."""
        ...

    def stop(self) -> None:
        """Stop both drives."""
        ...
