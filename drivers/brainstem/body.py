"""The mapping task's Body on a BrainStem: four SRF08s, a CMPS03 and two drive servos.

Motions follow board.cpp: forward drives in short pulses until the anchor sonar has
changed by one cell; a turn pulses until the compass reads the next cardinal bearing.
Three things differ, each because the thesis's robots suffered from it:

* the forward goal is the middle of the next cell (the reading that is half a cell past
  a whole number of cells), not "the last reading minus 16", so stopping a little long
  or short does not add up from cell to cell; and a forward that follows a completed
  forward on the same anchor aims one cell past the last goal instead, since snapping a
  long, noisy reading to the nearest middle is what can count a cell twice;
* pulses are proportional to what is left, with the speed estimate refined from every
  pulse the sensors measured, instead of fixed 500 ms / 250 ms pulses and a 70-degree
  goal that relied on the robot coasting on;
* every loop is bounded: a motion the sensors see make no progress returns a failed
  :class:`MoveResult`, and a stem that stops answering raises the link's typed error
  (:class:`LinkDownError`, :class:`ReplyTimeoutError`, :class:`NotFoundError`).

A forward's result says whether the robot is now in the next cell, since that is what
the mapping task believes of it: one that gives up (no progress, out of pulses) within
half a cell of its goal has crossed into the next cell and succeeds, off its middle; one
that chains on the last goal does so only if the anchor still reads what it read when
that forward stopped, for an anchor that moved meanwhile (a teammate) would send the
robot cells past the next.

Pulses sleep on the link's clock: real time on hardware, and on an emulated stem its
virtual time, so that a pulse lasts exactly as long as asked however busy the host is.
:meth:`BrainStemBody.interrupt` ends any of them, and any reply wait, from another thread.
"""

from __future__ import annotations

import logging

from collective.body import MoveResult
from collective.drivers.brainstem import codec
from collective.drivers.brainstem.calibration import SIDES, Calibration
from collective.drivers.brainstem.devices import Cmps03, Ranging, Servo, Srf08, Units
from collective.drivers.brainstem.errors import BadReplyError, ParameterError
from collective.drivers.brainstem.link import Link
from collective.heading import Heading

log = logging.getLogger(__name__)

#: Pulses in a row that move nothing the sensors can see before a motion gives up.
STALL_PULSES = 3


def signed_angle(to: float, frm: float) -> float:
    """The turn from ``frm`` to ``to`` in degrees, -180..180, clockwise positive."""
    return (to - frm + 180.0) % 360.0 - 180.0


class BrainStemBody:
    """:class:`collective.body.Body` on a BrainStem link."""

    def __init__(self, link: Link, calibration: Calibration | None = None) -> None:
        self.link = link
        self.cal = cal = calibration or Calibration()
        self.sonars = {side: Srf08(link, cal.sonars[side], cal.ranging_s, cal.byte_s) for side in SIDES}
        self.compass_device = Cmps03(link, cal.compass)
        self.right = Servo(link, cal.right_servo)
        self.left = Servo(link, cal.left_servo)
        self._speed = cal.forward_inches_per_s
        self._turn_rate = cal.turn_degrees_per_s
        self._light: dict[str, int] = {}
        #: Motions so far; a light reading is only reused within the same pose.
        self.motions = 0
        self._light_at: dict[str, int] = {}
        self.misreads = 0
        #: (motions, anchor, goal, last reading) of the last forward that reached its goal.
        self._last_goal: tuple[int, str, float, int] | None = None

    # -- sensing ------------------------------------------------------------------------
    def _ranging(self, side: str) -> Ranging:
        if side not in self.sonars:
            raise ParameterError(f"a side is one of {', '.join(SIDES)}, not {side!r}")
        r = self.sonars[side].range(Units.INCH)
        self._light[side], self._light_at[side] = r.light, self.motions
        return r

    def sonar(self, side: str) -> int:
        """One ranging on ``side`` in whole inches from the robot's middle, as the mapping
        counts cells (a sonar face ``sonar_offset_inches`` off the middle is allowed
        for); 0 = no echo (or a misread)."""
        return self._from_middle(self._raw(side))

    def _raw(self, side: str) -> int:
        """One ranging on ``side`` from the sonar's face (the driver's own anchors work on these)."""
        return self._in_range(self._ranging(side).range)

    def _in_range(self, value: int) -> int:
        """A ranging, or 0 (no echo) beyond the sonar's calibrated range."""
        return value if value <= self.cal.sonar_range_inches else 0

    def _from_middle(self, raw: int) -> int:
        # A reading near a cell edge marks neither cell beside it (README, "The mapping
        # task"), so a face off the middle must not shift every reading toward an edge.
        return max(1, round(raw + self.cal.sonar_offset_inches)) if raw else 0

    def light(self, side: str) -> int:
        """The light sensor on ``side``, from its sonar's last ranging at this pose."""
        self.link.check_interrupted()   # a kept reading is not handed out after an interrupt either
        if self._light_at.get(side) != self.motions:
            self._ranging(side)
        return self._light[side]

    def compass(self) -> float:
        """Grid bearing in degrees (the CMPS03's plus the calibrated offset)."""
        for attempt in range(self.cal.retries + 1):
            try:
                return (self.compass_device.bearing() + self.cal.compass_offset_degrees) % 360.0
            except BadReplyError:
                if attempt == self.cal.retries:
                    raise
        raise AssertionError("unreachable")

    def sense(self) -> tuple[dict[str, int], float]:
        """All four sonars (pinged together, read one by one; from the robot's middle, as
        :meth:`sonar`) and the compass."""
        for sonar in self.sonars.values():
            sonar.ping(Units.INCH)
        self.link.settle(self.cal.ranging_s + 16 * self.cal.byte_s)
        ranges = {}
        for side, sonar in self.sonars.items():
            r = sonar.collect(Units.INCH)
            self._light[side], self._light_at[side] = r.light, self.motions
            ranges[side] = self._from_middle(self._in_range(r.range))
        return ranges, self.compass()

    def _steady_range(self, side: str, previous: int | None = None) -> int:
        """A ranging with zero misreads retried; a zero that persists keeps ``previous``.

        Beyond ``cal.far_inches`` it is the median of ``cal.far_readings`` rangings: the
        noise grows with the range, and a forward's goal is the nearest cell middle to
        the reading, so one reading a few inches off on a robot already a few inches off
        its own middle would count a cell twice (or not at all).
        """
        first = self._nonzero(side)
        if not first:
            return previous or 0
        if first <= self.cal.far_inches:
            return first
        readings = sorted([first, *filter(None, (self._nonzero(side) for _ in range(self.cal.far_readings - 1)))])
        return readings[len(readings) // 2]

    def _nonzero(self, side: str) -> int:
        """One ranging on ``side``, with zero misreads retried; 0 if they persist."""
        for _ in range(self.cal.zero_retries + 1):
            value = self._raw(side)
            if value:
                return value
            self.misreads += 1
        return 0

    # -- driving ------------------------------------------------------------------------
    def _drive(self, positions: tuple[int, int], seconds: float) -> None:
        right, left = positions
        self.right.set(right)
        self.left.set(left)
        try:
            self.link.sleep(seconds)
        finally:
            if not self.link.interrupted:   # interrupt() has stopped the treads itself
                self.stop()

    def stop(self) -> None:
        """Both drive servos to the stop position."""
        self.right.set(self.cal.stop)
        self.left.set(self.cal.stop)

    def interrupt(self) -> None:
        """Stop the body from any thread, at any moment: it drives and waits no more.

        Whatever the body is doing (waiting for a reply, a ranging or a drive pulse)
        raises :class:`BodyStopped` at once, and so does every later call; both drives
        are then sent to the stop position once, after anything the body was sending,
        with the wait for the line bounded (:meth:`Link.interrupt`).
        """
        self.link.interrupt([codec.servo_abs(servo.module, servo.index, self.cal.stop)
                             for servo in (self.right, self.left)])

    def _pulse(self, remaining: float, rate: float) -> float:
        return min(max(remaining / rate, self.cal.min_pulse_s), self.cal.max_pulse_s)

    def _goal(self, reading: int, anchor: str) -> float:
        """The anchor reading with the robot in the middle of the next cell."""
        cell, half = self.cal.cell_inches, self.cal.cell_inches / 2
        middle = reading + self.cal.sonar_offset_inches
        cells = round((middle - half) / cell) + (-1 if anchor == "front" else 1)
        return cells * cell + half - self.cal.sonar_offset_inches

    def _farthest(self, anchor: str, reading: int) -> int:
        """The farthest ``anchor`` reads during a forward: a back anchor grows by a cell."""
        return reading + (self.cal.cell_inches if anchor == "back" else 0)

    def _near_edge(self, anchor: str, reading: int) -> bool:
        """Whether ``anchor`` reads within a cell of the sonar's range at some point of a forward.

        There echoes from past the range read as nothing and the rest bias the median
        short, by more than the half cell a forward's goal may be off.
        """
        return self._farthest(anchor, reading) > self.cal.sonar_range_inches - self.cal.cell_inches

    def _pick_anchor(self, asked: str | None, reading: int) -> tuple[str | None, int]:
        """The anchor to measure a forward on, when ``asked`` read nothing or near the edge of the range.

        The first of the asked one, front and back that is well inside the range; else
        the one that stays farthest from the edge; else none (dead reckoning).
        """
        readings = [(asked, reading)] if asked and reading else []
        readings += [(side, self._steady_range(side)) for side in ("front", "back") if side != asked]
        inside = [(side, r) for side, r in readings if r and not self._near_edge(side, r)]
        if inside:
            return inside[0]
        return min(((side, r) for side, r in readings if r), key=lambda c: self._farthest(*c), default=(None, 0))

    def forward(self, anchor: str | None) -> MoveResult:
        """Drive one cell forward, measured on ``anchor`` (``front``/``back``) or dead-reckoned."""
        if anchor not in (None, "front", "back"):
            raise ParameterError(f"an anchor is 'front', 'back' or None, not {anchor!r}")
        reading = self._steady_range(anchor) if anchor else 0
        if anchor is None or not reading or self._near_edge(anchor, reading):
            anchor, reading = self._pick_anchor(anchor, reading)
        self.motions += 1
        if anchor is None:
            return self._dead_reckon()
        if anchor == "front" and reading <= self.cal.cell_inches / 2 + self.cal.anchor_tolerance_inches:
            return MoveResult(False, 0, f"the cell ahead is occupied ({reading} in on the front sonar)")
        sign = 1 if anchor == "front" else -1   # a front reading shrinks as we go, a back one grows
        last = self._last_goal
        if (last is not None and last[:2] == (self.motions - 1, anchor)
                and abs(reading - last[3]) <= self.cal.cell_inches / 2):
            goal = last[2] - sign * self.cal.cell_inches
        else:
            goal = self._goal(reading, anchor)
        pulses = stalls = 0
        while (remaining := sign * (reading - goal)) > self.cal.anchor_tolerance_inches:
            if pulses >= self.cal.max_pulses:
                return self._short(remaining, pulses, f"still {remaining:.0f} in short after {pulses} pulses")
            # Never slower than calibrated: a pulse that slipped must not make the next one overshoot.
            seconds = self._pulse(remaining, max(self._speed, self.cal.forward_inches_per_s))
            self._drive(self.cal.forward, seconds)
            pulses += 1
            now = self._steady_range(anchor, reading)
            moved = sign * (reading - now)
            reading = now
            if moved >= 1:
                stalls = 0
                self._speed = 0.5 * self._speed + 0.5 * moved / seconds
            else:
                stalls += 1
                if stalls >= STALL_PULSES:
                    return self._short(sign * (reading - goal), pulses, f"no progress on the {anchor} sonar ({now} in)")
        self._last_goal = (self.motions, anchor, goal, reading)
        self._hold_heading()
        return MoveResult(True, max(pulses, 1))

    def _short(self, remaining: float, pulses: int, why: str) -> MoveResult:
        """A forward that gave up ``remaining`` inches short: done if that is inside the next cell."""
        if remaining >= self.cal.cell_inches / 2:
            return MoveResult(False, pulses, why)
        self._hold_heading()
        return MoveResult(True, pulses, f"{why}, but inside the next cell")

    def _dead_reckon(self) -> MoveResult:
        left, pulses = float(self.cal.cell_inches), 0
        while left > 0 and pulses < self.cal.max_pulses:
            seconds = self._pulse(left, self._speed)
            self._drive(self.cal.forward, seconds)
            left -= seconds * self._speed
            pulses += 1
        self._hold_heading()
        return MoveResult(True, pulses, "dead-reckoned: no anchor in sonar range")

    def _hold_heading(self) -> None:
        """After driving, turn back onto the cardinal bearing if the treads pulled us off it."""
        bearing = self.compass()
        target = Heading.from_degrees(bearing).degrees
        if abs(signed_angle(target, bearing)) > self.cal.turn_tolerance_degrees:
            self._turn_to(target, bearing)

    def turn(self, direction: int) -> MoveResult:
        """Turn 90 degrees, +1 right, -1 left, until the compass agrees within tolerance."""
        if direction not in (1, -1):
            raise ParameterError(f"a turn is +1 (right) or -1 (left), not {direction!r}")
        bearing = self.compass()
        target = (Heading.from_degrees(bearing).degrees + 90.0 * direction) % 360.0
        self.motions += 1
        return self._turn_to(target, bearing)

    def _turn_to(self, target: float, bearing: float) -> MoveResult:
        pulses = stalls = 0
        while pulses < self.cal.max_pulses:
            error = signed_angle(target, bearing)
            if abs(error) <= self.cal.turn_tolerance_degrees:
                return MoveResult(True, max(pulses, 1))
            seconds = self._pulse(abs(error), self._turn_rate)
            self._drive(self.cal.turn_right if error > 0 else self.cal.turn_left, seconds)
            pulses += 1
            now = self.compass()
            turned = abs(signed_angle(now, bearing))
            if turned >= 2.0:
                stalls = 0
                self._turn_rate = 0.5 * self._turn_rate + 0.5 * turned / seconds
            else:
                stalls += 1
                if stalls >= STALL_PULSES:
                    return MoveResult(False, pulses, f"the compass did not move ({now:.1f} degrees)")
            bearing = now
        return MoveResult(False, pulses, f"{signed_angle(target, bearing):.0f} degrees off after {pulses} pulses")
