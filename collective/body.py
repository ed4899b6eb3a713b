"""The Body interface: what a task needs from a robot's hardware.

A body has four sonars and four light sensors on its sides (``front``, ``right``,
``back``, ``left``), a compass, and three motions: forward one cell, a 90-degree turn,
stop. The simulator's body and the BrainStem body both implement it, so the behaviors
above never know which one they drive.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


#: Cycles failing in a row (the body, or the task raising) that fault a robot: it leaves
#: the ring, in a robot process and in the local team alike.
FAULT_AFTER = 3


class BodyError(RuntimeError):
    """A body failed: its hardware (or the world behind a simulated one) did not answer,
    answered nonsense, or could not move. Every body raises this or a subclass of it, so
    the robot's control loop has one thing to count, log and recover from."""


class BodyInterrupted(BodyError):
    """A body call cut short by the body's ``interrupt()``: the robot is stopping, and this
    is no failure to count."""


@dataclass(frozen=True, slots=True)
class BodySpec:
    """What a body is, as behaviors need to know it: cell size, sonar reach and margin,
    light reach.

    A simulated body's world says this (``collective world`` tells each robot); a real
    one's comes from its robot TOML.
    """

    cell_inches: int = 16
    sonar_range_inches: int = 240
    #: Farthest a light target is seen, in cells (0: the sensor sees only ambient light).
    light_range_cells: int = 6
    #: How near a cell edge a reading says nothing of the two cells beside it: these
    #: inches plus this fraction of the reading (README, "The mapping task"). The
    #: defaults suit the simulator's noise; a real sonar's error may want others.
    sonar_margin_inches: float = 3.0
    sonar_margin_fraction: float = 0.01

    def to_wire(self) -> dict[str, float]:
        return {"cell_inches": self.cell_inches, "sonar_range_inches": self.sonar_range_inches,
                "light_range_cells": self.light_range_cells, "sonar_margin_inches": self.sonar_margin_inches,
                "sonar_margin_fraction": self.sonar_margin_fraction}

    @classmethod
    def from_wire(cls, wire: object) -> BodySpec:
        """Check a spec received from a world; raises :class:`BodyError` if it is unusable."""
        if not isinstance(wire, dict):
            raise BodyError(f"a body spec must be a map, got {wire!r}")
        try:
            spec = cls(**{k: int(wire[k]) for k in ("cell_inches", "sonar_range_inches", "light_range_cells")
                          if k in wire},
                       **{k: float(wire[k]) for k in ("sonar_margin_inches", "sonar_margin_fraction") if k in wire})
        except (TypeError, ValueError) as err:
            raise BodyError(f"bad body spec {wire!r}: {err}") from None
        if spec.cell_inches <= 0 or spec.sonar_range_inches <= 0 or spec.light_range_cells < 0:
            raise BodyError(f"bad body spec {wire!r}: sizes must be positive")
        if not spec.margin_ok():
            raise BodyError(f"bad body spec {wire!r}: a sonar margin is 0 or more, under a cell and a whole reading")
        return spec

    def margin_ok(self) -> bool:
        """Whether the sonar margin is usable: 0 or more, under a cell and a whole reading."""
        return 0 <= self.sonar_margin_inches < self.cell_inches and 0 <= self.sonar_margin_fraction < 1


@dataclass(frozen=True, slots=True)
class MoveResult:
    """How a motion went: whether it completed, how many drive pulses it took, and why not."""

    ok: bool
    pulses: int = 1
    detail: str = ""


class Body(Protocol):
    """A robot's sensors and motors, one call per reading or motion."""

    def sonar(self, side: str) -> int:
        """Range to the nearest object on ``side`` in whole inches from the robot's middle;
        0 = no echo or a misread."""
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
