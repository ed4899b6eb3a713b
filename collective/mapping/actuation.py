"""Actuator management (thesis 5.2): carry out the board's motion command, last in a cycle.

Three motions: forward one cell, a 90-degree turn left or right. It refuses to drive
into a full cell or a teammate (the thesis threw up an error; so do we, on the board as
``error``) and checks a turn against the compass before believing it.

A motion whose answer never came (a body behind a network that gave up waiting) may
still have been made; so may a turn whose compass did not answer after it. The pose
stays as it was, and the next cycle settles the motion before it reads a sensor
(:class:`MotionSettling`, first of the cycle): the body says how it went (or the compass
where the robot faces), and the pose follows, so the robot never maps from where it is not.
"""

from __future__ import annotations

import logging

from collective.body import Body, BodyError, MoveResult
from collective.heading import Heading, step
from collective.mapping.board import MappingBoard

log = logging.getLogger(__name__)
TURNS = {"left": -1, "right": 1}


class ActuatorManagement:
    """Executes ``motion`` (``forward``, ``left``, ``right``) and updates ``pose``."""

    name = "actuators"

    def __init__(self, body: Body) -> None:
        self.body = body
        self.pulses = 0
        #: A motion not yet brought into the pose: the motion, the pose it started from,
        #: and how it went (``None``: the body gave up waiting to hear; else a turn whose
        #: compass did not answer after it).
        self.unsettled: tuple[str, tuple[int, int, Heading], MoveResult | None] | None = None

    def run(self, board: MappingBoard) -> None:
        bb = board.blackboard
        motion = bb.take("motion", self.name)
        bb.update("last_motion", motion, self.name)
        if motion is None:
            return
        pose = x, y, heading = board.pose
        if motion == "forward" and not board.side_free("front"):
            self._error(board, f"refused to drive into the occupied cell {step((x, y), heading)}")
            return
        if motion != "forward" and motion not in TURNS:
            self._error(board, f"unknown motion command {motion!r}")
            return
        try:
            result = self.body.forward(bb.read("anchor")) if motion == "forward" else self.body.turn(TURNS[motion])
        except BodyError:
            self.unsettled = (motion, pose, None)
            raise
        self._made(board, motion, pose, result)

    def settle(self, board: MappingBoard) -> None:
        """Learn how an unsettled motion went, from a body that can tell (its ``settle``),
        or, for a turn that was answered, from the compass, and move the pose accordingly;
        raises :class:`BodyError` while the body cannot answer (the motion stays
        unsettled). A body that cannot tell leaves the pose."""
        if self.unsettled is None:
            return
        motion, pose, result = self.unsettled
        if result is None:
            ask = getattr(self.body, "settle", None)
            result = ask() if ask is not None else None
            if result is not None:
                log.warning("%s: the %s asked for in an earlier cycle was answered: %s", board.robot, motion,
                            "made" if result.ok else f"not made ({result.detail})")
        self.unsettled = None
        if result is not None:
            self._made(board, motion, pose, result)

    def _made(self, board: MappingBoard, motion: str, pose: tuple[int, int, Heading], result: MoveResult) -> None:
        """Bring the pose up to date with how ``motion``, begun at ``pose``, went."""
        x, y, heading = pose
        if motion == "forward":
            self.pulses += result.pulses
            if not result.ok:
                self._error(board, f"forward failed: {result.detail}")
                return
            nx, ny = step((x, y), heading)
            board.set_pose(nx, ny, heading, self.name)
            return
        expected = heading.right() if motion == "right" else heading.left()
        try:
            measured = Heading.from_degrees(self.body.compass())
        except BodyError:
            self.unsettled = (motion, pose, result)  # turned (or not): the compass tells next cycle
            raise
        self.pulses += result.pulses
        if not result.ok or measured is not expected:
            self._error(board, f"turn {motion} ended facing {measured.name}, not {expected.name}"
                               + (f": {result.detail}" if result.detail else ""))
            expected = measured  # the compass is the truth about where we face
        board.set_pose(x, y, expected, self.name)

    def _error(self, board: MappingBoard, message: str) -> None:
        board.blackboard.put("error", message, self.name)


class MotionSettling:
    """First of a cycle: settles the motion a cycle before gave up waiting for (see
    :meth:`ActuatorManagement.settle`), so that sensing reads from the pose the body is at."""

    name = "settling"

    def __init__(self, actuators: ActuatorManagement) -> None:
        self.actuators = actuators

    def run(self, board: MappingBoard) -> None:
        self.actuators.settle(board)
